"""The report's figures (matplotlib, drawn off-screen to PNG files).

Each function draws one figure from table groups (`rl.experiments.summary.Group`) and returns
the caption, or None when the store holds no data for it (the report then says so).
"""

from __future__ import annotations

import math
import statistics
import warnings
from collections.abc import Sequence
from pathlib import Path

import matplotlib
import matplotlib.ticker

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np

from rl.experiments.published import PublishedRow
from rl.experiments.summary import IMPORTED, PARTIAL, RAN, Group, best_at

__all__ = [
    "dense_vs_episodic",
    "learning_curves",
    "solve_distribution",
    "vae_by_epoch",
    "vae_by_latent",
]

_DPI = 110


def _save(figure: plt.Figure, path: Path) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    figure.tight_layout()
    figure.savefig(path, dpi=_DPI)
    plt.close(figure)


def _grid(groups: Sequence[Group]) -> np.ndarray:
    top = max(g.key["budget"] for g in groups)
    return np.unique(np.round(np.logspace(0, math.log10(top), 60)))


def _curve_mean(group: Group, xs: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    values = []
    for curve in group.curves:
        row = [best_at(curve["points"], x) for x in xs]
        values.append([np.nan if v is None else v for v in row])
    table = np.array(values, dtype=float)
    # Points before a seed's first evaluation are NaN; a column with no seed yet is NaN too,
    # which numpy warns about (a RuntimeWarning, not a floating-point state).
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        return np.nanmean(table, 0), np.nanmin(table, 0), np.nanmax(table, 0)


def learning_curves(groups: Sequence[Group], path: Path, title: str) -> str | None:
    """Best-so-far return against the budget, one line per task, for one method and suite."""
    drawn = [g for g in groups if g.status in (RAN, PARTIAL, IMPORTED)]
    if not drawn:
        return None
    figure, axes = plt.subplots(figsize=(9.5, 4.5))
    colours = plt.get_cmap("tab10")
    xs = _grid(drawn)
    bands = False
    for index, group in enumerate(drawn):
        colour = colours(index % 10)
        task = group.key["task"]
        if group.status in (RAN, PARTIAL) and group.curves:
            mean, low, high = _curve_mean(group, xs)
            axes.plot(xs, mean, color=colour, label=f"{task} (n={group.n})")
            axes.fill_between(xs, low, high, color=colour, alpha=0.15, linewidth=0)
            bands = True
        elif group.metrics.get("mean_best_at"):
            at = sorted((int(k), v) for k, v in group.metrics["mean_best_at"].items())
            axes.plot(
                [x for x, _ in at], [v for _, v in at], "o--", color=colour,
                label=f"{task} (n={group.n}, imported)",
            )  # fmt: skip
    unit = next((g.metrics.get("budget_unit") for g in drawn if g.metrics), None)
    axes.set_xscale("log")
    axes.set_xlabel(unit or "budget")
    axes.set_ylabel("best return so far")
    axes.set_ylim(-0.02, 1.05)
    axes.set_title(title)
    axes.grid(alpha=0.3)
    axes.legend(fontsize=7, loc="upper left", bbox_to_anchor=(1.01, 1.0))
    _save(figure, path)
    spread = (
        "lines: mean over seeds; shaded: the range over seeds"
        if bands
        else "means over seeds at 10^2, 10^3, ... (the imported summaries keep no spread)"
    )
    return f"{title}: best return so far against {unit or 'the budget'} ({spread})."


def solve_distribution(groups: Sequence[Group], path: Path, title: str) -> str | None:
    """Evaluations to reach return 1.0, every seed as a dot, per task (solved seeds only)."""
    drawn = [g for g in groups if g.status in (RAN, PARTIAL) and g.metrics.get("to_solve")]
    if not any(n is not None for g in drawn for n in g.metrics["to_solve"]):
        return None  # no seed solved its task: no dot to draw on the log scale
    # Wide enough for one readable task name per column.
    figure, axes = plt.subplots(figsize=(max(7.5, 0.95 * len(drawn) + 1.0), 4.2))
    rng = np.random.default_rng(0)  # jitter only
    labels = []
    for index, group in enumerate(drawn):
        solved = [n for n in group.metrics["to_solve"] if n is not None]
        xs = index + rng.uniform(-0.15, 0.15, len(solved))
        axes.scatter(xs, solved, s=14, alpha=0.8)
        if solved:
            axes.hlines(statistics.median(solved), index - 0.3, index + 0.3, color="black")
        labels.append(f"{group.key['task']}\n{len(solved)}/{group.n}")
    axes.set_xticks(range(len(drawn)), labels, fontsize=7)
    axes.set_xlim(-0.6, len(drawn) - 0.4)
    axes.set_yscale("log")
    plain = matplotlib.ticker.FuncFormatter(lambda value, _: f"{value:,.0f}")
    axes.yaxis.set_major_formatter(plain)
    solved_counts = [n for g in drawn for n in g.metrics["to_solve"] if n is not None]
    if max(solved_counts) / min(solved_counts) < 100:  # few decades: label the minor ticks too
        axes.yaxis.set_minor_formatter(plain)
        axes.tick_params(axis="y", which="minor", labelsize=7)
    else:
        axes.yaxis.set_minor_formatter(matplotlib.ticker.NullFormatter())
    axes.set_ylabel("evaluations to reach 1.0")
    axes.set_title(title)
    axes.grid(alpha=0.3, axis="y")
    _save(figure, path)
    return (
        f"{title}: evaluations to reach return 1.0, one dot per solved seed (black bar: their "
        "median; under each task: seeds solved / seeds run)."
    )


def vae_by_epoch(groups: Sequence[Group], path: Path, title: str) -> str | None:
    """Program and execution reconstruction per epoch, one line per trained model."""
    drawn = [(g, c) for g in groups for c in g.curves if c.get("points")]
    if not drawn:
        return None
    figure, axes = plt.subplots(figsize=(7, 4))
    colours = plt.get_cmap("tab10")
    for index, (group, curve) in enumerate(drawn):
        colour = colours(index % 10)
        name = f"latent {group.key['latent']}"
        epochs = [p[0] for p in curve["points"]]
        axes.plot(epochs, [100 * p[1] for p in curve["points"]], "o-", color=colour,
                  label=f"{name}: program")  # fmt: skip
        if curve.get("execution"):
            axes.plot(epochs, [100 * p[1] for p in curve["execution"]], "s--", color=colour,
                      label=f"{name}: execution")  # fmt: skip
    axes.set_xlabel("epoch")
    axes.xaxis.set_major_locator(matplotlib.ticker.MaxNLocator(integer=True))
    axes.set_ylabel("reconstruction on the validation programs (%)")
    axes.set_title(title)
    axes.grid(alpha=0.3)
    axes.legend(fontsize=8)
    _save(figure, path)
    return f"{title}: program (solid) and execution (dashed) reconstruction after each epoch."


def vae_by_latent(
    groups: Sequence[Group], published: Sequence[PublishedRow], path: Path, title: str
) -> str | None:
    """Reconstruction against the latent size, ours beside the paper's."""
    drawn = sorted(
        (g for g in groups if g.status in (RAN, PARTIAL) and g.metrics),
        key=lambda g: g.key["latent"],
    )
    if len(drawn) < 2:
        return None
    figure, axes = plt.subplots(figsize=(7, 4))
    latents = [g.key["latent"] for g in drawn]
    axes.plot(latents, [100 * g.metrics["program_accuracy"] for g in drawn], "o-",
              label="ours: program")  # fmt: skip
    axes.plot(latents, [100 * g.metrics["execution_accuracy"] for g in drawn], "s-",
              label="ours: execution")  # fmt: skip
    for row in published:
        keys = sorted(int(k) for k in row.values)
        axes.plot(keys, [100 * row.values[str(k)] for k in keys], ":", marker="x",
                  label=f"paper: {row.row}")  # fmt: skip
    axes.set_xscale("log", base=2)
    axes.set_xticks(latents, [str(v) for v in latents])
    axes.set_xlabel("latent size")
    axes.set_ylabel("reconstruction (%)")
    axes.set_title(title)
    axes.grid(alpha=0.3)
    axes.legend(fontsize=8)
    _save(figure, path)
    return (
        f"{title}: reconstruction at the best epoch against the latent size, ours and the paper's."
    )


_META_POLICY_METHODS = ("hprl-ppo", "hprl-sac")


def reward_of(group: Group) -> str | None:
    """A meta-policy entry's reward, dense or episodic (an entry that sets none has the meta
    environment's default, dense); None for the other methods."""
    if group.key.get("method") not in _META_POLICY_METHODS:
        return None
    return str(group.key.get("config", {}).get("reward", "dense"))


def dense_vs_episodic(groups: Sequence[Group], path: Path, title: str) -> str | None:
    """Learning curves of the same method with dense and with episodic reward, per task."""
    drawn = [
        g for g in groups
        if g.status in (RAN, PARTIAL) and g.curves
        and reward_of(g) in ("dense", "episodic")
    ]  # fmt: skip
    if not drawn:
        return None
    tasks = sorted({g.key["task"] for g in drawn})
    figure, panels = plt.subplots(1, len(tasks), figsize=(4.5 * len(tasks), 3.8), squeeze=False)
    for axes, task in zip(panels[0], tasks, strict=True):
        for group in (g for g in drawn if g.key["task"] == task):
            xs = _grid([group])
            mean, low, high = _curve_mean(group, xs)
            axes.plot(xs, mean, label=f"{group.label} (n={group.n})")
            axes.fill_between(xs, low, high, alpha=0.15, linewidth=0)
        axes.set_xscale("log")
        axes.set_title(task)
        axes.set_xlabel(drawn[0].metrics.get("budget_unit") or "budget")
        axes.set_ylabel("return")
        axes.grid(alpha=0.3)
        axes.legend(fontsize=8)
    figure.suptitle(title)
    _save(figure, path)
    return f"{title}: mean over seeds (shaded: range) with dense and with episodic reward."
