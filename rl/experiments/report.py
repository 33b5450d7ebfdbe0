"""`karel experiment report`: Markdown and HTML (figures embedded) from a results store.

The report lays out one section per experiment file kept in the store: tables of mean ± std
over seeds with the number of seeds, each next to the published numbers it is compared with
(`published.toml`, with their sources), and the figures. A cell the store does not hold is
written `missing`; nothing is filled in. Imported summaries are marked † and their files named.
"""

from __future__ import annotations

import base64
import html
import math
import re
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from karel_lang.fileio import atomic_write_text
from rl.experiments import figures
from rl.experiments.published import PublishedRow, published_rows
from rl.experiments.spec import Experiment
from rl.experiments.store import Store
from rl.experiments.summary import IMPORTED, MISSING, PARTIAL, RAN, Group, groups

__all__ = ["build_report"]

MARKDOWN_FILE = "results.md"
HTML_FILE = "results.html"
FIGURES_DIR = "figures"


@dataclass
class _Doc:
    """The report as blocks, rendered to Markdown and to HTML."""

    blocks: list[tuple[str, Any]] = field(default_factory=list)

    def heading(self, level: int, text: str) -> None:
        self.blocks.append(("heading", (level, text)))

    def text(self, text: str) -> None:
        self.blocks.append(("text", text))

    def table(self, header: list[str], rows: list[list[str]]) -> None:
        self.blocks.append(("table", (header, rows)))

    def items(self, items: list[str]) -> None:
        self.blocks.append(("items", items))

    def image(self, path: Path, relative: str, caption: str) -> None:
        self.blocks.append(("image", (path, relative, caption)))

    def markdown(self) -> str:
        out: list[str] = []
        for kind, value in self.blocks:
            if kind == "heading":
                out.append(f"{'#' * value[0]} {value[1]}")
            elif kind == "text":
                out.append(value)
            elif kind == "table":
                header, rows = value
                lines = [" | ".join(header), " | ".join("---" for _ in header)]
                lines += [" | ".join(row) for row in rows]
                out.append("\n".join(lines))
            elif kind == "items":
                out.append("\n".join(f"- {item}" for item in value))
            else:
                _, relative, caption = value
                out.append(f"![{caption}]({relative})\n\n*{caption}*")
        return "\n\n".join(out) + "\n"

    def html(self, title: str) -> str:
        out = [
            "<!DOCTYPE html>",
            f"<html><head><meta charset='utf-8'><title>{html.escape(title)}</title>",
            "<style>body{font-family:sans-serif;max-width:75em;margin:2em auto;padding:0 1em}"
            "table{border-collapse:collapse;margin:1em 0;font-size:90%}"
            "td,th{border:1px solid #ccc;padding:.25em .5em;text-align:right}"
            "td:first-child,th:first-child{text-align:left}figure{margin:1em 0}"
            "figcaption{font-style:italic}</style></head><body>",
        ]
        for kind, value in self.blocks:
            if kind == "heading":
                out.append(f"<h{value[0]}>{html.escape(value[1])}</h{value[0]}>")
            elif kind == "text":
                out.append(f"<p>{_inline(value)}</p>")
            elif kind == "table":
                header, rows = value
                out.append("<table><tr>" + "".join(f"<th>{_inline(h)}</th>" for h in header))
                for row in rows:
                    out.append("<tr>" + "".join(f"<td>{_inline(c)}</td>" for c in row) + "</tr>")
                out.append("</table>")
            elif kind == "items":
                out.append("<ul>" + "".join(f"<li>{_inline(i)}</li>" for i in value) + "</ul>")
            else:
                path, _, caption = value
                data = base64.b64encode(path.read_bytes()).decode("ascii")
                out.append(
                    f"<figure><img alt='{html.escape(caption)}' src='data:image/png;base64,"
                    f"{data}'><figcaption>{html.escape(caption)}</figcaption></figure>"
                )
        out.append("</body></html>")
        return "\n".join(out) + "\n"


def _inline(text: str) -> str:
    """Markdown's `code` and **bold** as HTML (the only inline markup the report writes)."""
    parts = html.escape(text).split("`")
    for i in range(1, len(parts), 2):
        parts[i] = f"<code>{parts[i]}</code>"
    joined = "".join(parts)
    bold = joined.split("**")
    for i in range(1, len(bold), 2):
        bold[i] = f"<b>{bold[i]}</b>"
    return "".join(bold)


class _Sources:
    """Footnote numbers for published rows and imported files, in order of first use."""

    def __init__(self) -> None:
        self.order: list[str] = []
        self.text: dict[str, str] = {}

    def ref(self, key: str, text: str) -> str:
        if key not in self.text:
            self.order.append(key)
            self.text[key] = text
        return f"[{self.order.index(key) + 1}]"

    def lines(self) -> list[str]:
        return [f"[{i + 1}] {self.text[key]}" for i, key in enumerate(self.order)]


def _mean_std(group: Group, digits: int, sources: _Sources, scale: float = 1.0) -> str:
    if group.status == MISSING or group.mean is None:
        return "missing" + (f" ({group.unfinished} unfinished)" if group.unfinished else "")
    text = f"{scale * group.mean:.{digits}f} ± {scale * (group.std or 0):.{digits}f}"
    text += f" ({_seeds_counted(group)})"
    if group.status == IMPORTED and group.source:
        text += f" †{sources.ref(group.source, group.source)}"
    return text


def _seeds_counted(group: Group) -> str:
    """`n=2`, or for a partial entry `n=1 of 3`, with its unfinished seeds when there are."""
    if group.status != PARTIAL:
        return f"n={group.n}"
    text = f"n={group.n} of {group.expected}"
    return text + (f"; {group.unfinished} unfinished" if group.unfinished else "")


def _published(row: PublishedRow, key: str | int, digits: int, scale: float = 1.0) -> str:
    value = row.value(key)
    if value is None:
        return "–"
    if row.metric == "median_evaluations_to_solve":
        return f"{value:,.0f}"
    mark = "*" if row.provenance_of(key) == "copied" else ""
    return f"{scale * value:.{digits}f}{mark}"


def _columns_label(experiment: Experiment, label: str, suite: str) -> str:
    suites = {s for m in experiment.methods for s in m.suites}
    return label if len(suites) == 1 else f"{label} ({suite})"


def _search_section(
    doc: _Doc, store: Store, experiment: Experiment, entries: list[Group], out: Path
) -> None:
    sources = _Sources()
    rows_by_id = published_rows()
    columns: list[tuple[Any, str, str]] = []  # (method entry, suite, label)
    for entry in experiment.methods:
        for suite in entry.suites:
            columns.append((entry, suite, _columns_label(experiment, entry.label, suite)))
    tasks: list[str] = []
    for group in entries:
        if group.key["task"] not in tasks:
            tasks.append(group.key["task"])
    lookup = {(g.label, g.key["suite"], g.key["task"], g.key["budget"]): g for g in entries}

    header = ["task"]
    for entry, suite, label in columns:
        for budget in entry.budgets:
            header.append(label if len(entry.budgets) == 1 else f"{label} @{budget:,}")
        for row_id in entry.compare:
            row = rows_by_id[row_id]
            if row.metric == "final_return" and row.suite in (None, suite):
                header.append(f"paper: {row.row} {sources.ref(row.id, row.source())}")
    table = []
    copied_seen = False
    for task in tasks:
        cells = [task]
        for entry, suite, _ in columns:
            for budget in entry.budgets:
                found = lookup.get((entry.label, suite, task, budget))
                cells.append("–" if found is None else _mean_std(found, 2, sources))
            for row_id in entry.compare:
                row = rows_by_id[row_id]
                if row.metric == "final_return" and row.suite in (None, suite):
                    cells.append(_published(row, task, 2))
                    copied_seen |= row.provenance_of(task) == "copied"
        table.append(cells)
    legend = "Final return, mean ± std over seeds (n: seeds"
    if any(g.unfinished for g in entries):
        legend += (
            "; unfinished: seeds started and not done, interrupted or running, not in the mean"
        )
    doc.text(legend + "):")
    doc.table(header, table)
    if copied_seen:
        doc.text("\\* copied by the paper's authors from an earlier paper (see its source).")

    for entry, suite, label in columns:
        for budget in entry.budgets:
            chosen = [g for g in entries if g.label == entry.label and g.key["suite"] == suite
                      and g.key["budget"] == budget]  # fmt: skip
            _search_detail(doc, experiment, entry, suite, label, budget, chosen, sources, out)
    # Dense against episodic reward: one figure over the entries that differ in their reward
    # (each is its own method entry, so a per-entry figure would show one curve).
    rewarded = [g for g in entries if figures.reward_of(g)]
    if len({figures.reward_of(g) for g in rewarded}) > 1:
        doc.heading(3, "Dense against episodic reward")
        title = experiment.title or "Dense against episodic reward"
        caption = _figure(
            doc, out, f"{experiment.name}-reward.png", figures.dense_vs_episodic, rewarded, title
        )
        if caption is None:
            doc.text("No run of these entries is in the store yet, so the figure is missing.")
    if sources.order:
        doc.text("Sources:")
        doc.items(sources.lines())


def _search_detail(
    doc: _Doc, experiment: Experiment, entry: Any, suite: str, label: str, budget: int,
    chosen: list[Group], sources: _Sources, out: Path,
) -> None:  # fmt: skip
    rows_by_id = published_rows()
    doc.heading(3, f"{label} on the {suite} suite, budget {budget:,}")
    config = ", ".join(f"{k}={v}" for k, v in entry.config.items()) or "defaults"
    doc.text(f"`{entry.method}` ({config}); seeds {_seed_text(entry.seeds)}.")
    if all(g.status == MISSING for g in chosen):
        # The numbers come from done cells only; unfinished ones are counted, not scored.
        grid = f"experiments/{experiment.name}.toml"
        unfinished = sum(g.unfinished for g in chosen)
        doc.text(
            f"No cell done yet, of {sum(g.expected for g in chosen)}"
            + (f"; {unfinished} unfinished (interrupted or running)" if unfinished else "")
            + f". `karel experiment status {grid}` lists them; `karel experiment run {grid}` "
            "runs the missing and resumes the interrupted."
        )
        return
    checkpoints = [c for c in experiment.checkpoints if c <= budget]
    medians = [rows_by_id[r] for r in entry.compare
               if rows_by_id[r].metric == "median_evaluations_to_solve"]  # fmt: skip
    header = ["task", *[f"@{_power(c)}" for c in checkpoints], "final ± std", "solved"]
    header += ["median to solve"]
    header += [f"paper: median {sources.ref(r.id, r.source())}" for r in medians]
    header += ["budget unit", "mean used", "executions (one start state)", "evals/s"]
    logged = any(g.metrics.get("training_return") is not None for g in chosen)
    if logged:
        header.append("last-10 training return")
    table = []
    for group in chosen:
        m = group.metrics
        at = m.get("mean_best_at", {})
        row = [group.key["task"], *[_num(at.get(str(c)), 3) for c in checkpoints]]
        row.append(_mean_std(group, 3, sources))
        row.append("missing" if group.status == MISSING else f"{m.get('solved', 0)}/{group.n}")
        median = m.get("median_evaluations_to_solve")
        row.append("–" if median is None else f"{median:,.0f}")
        row += [_published(r, group.key["task"], 0) for r in medians]
        row.append(m.get("budget_unit") or "–")
        row.append(_num(m.get("evaluations"), 0, thousands=True))
        row.append(_num(m.get("executions"), 0, thousands=True))
        row.append(_num(m.get("evaluations_per_second"), 0, thousands=True))
        if logged:
            row.append(_num(m.get("training_return"), 3))
        table.append(row)
    doc.table(header, table)
    if logged:
        doc.text(
            "final ± std is the evaluation return (the best deterministic policy's return on the "
            "suite's fixed evaluation configurations); last-10 training return is the authors' "
            "logged metric: the mean return of the last 10 training episodes of the stochastic "
            "policy at the end of the run, mean over seeds. The comparison tables quote the "
            "evaluation return."
        )
    doc.text(
        "@N: mean best return within the first N units of budget; median to solve: over all "
        "seeds, unsolved ones counting as never (– when half or more never solve); "
        "executions: budget used × the program runs one unit stands for (an evaluation runs "
        "the program on every start state of the suite, a macro step runs one program once), "
        "so methods with different budget units meet on one axis."
    )
    stem = _file_stem(f"{experiment.name}-{entry.label}-{suite}-{budget}")
    title = f"{label}, {suite} suite"
    _figure(doc, out, f"{stem}-curves.png", figures.learning_curves, chosen, title)
    if entry.method in ("hc", "shc", "chc"):
        caption = _figure(
            doc, out, f"{stem}-to-solve.png", figures.solve_distribution, chosen,
            f"{label}: evaluations to solve, {suite} suite",
        )  # fmt: skip
        if caption is None and any(g.status in (RAN, PARTIAL) for g in chosen):
            doc.text(
                "No seed reached return 1.0: there is no distribution of evaluations to solve."
            )
        elif caption is None:
            doc.text(
                "The distribution of evaluations to solve needs the per-seed runs; the store "
                "holds only imported summaries for this grid, so that figure is missing."
            )


def _file_stem(text: str) -> str:
    """A figure's file name from its experiment and entry: lower case, and every run of
    characters other than letters, digits, '.' and '-' one '_' (labels hold '+', ',', spaces)."""
    return re.sub(r"[^a-z0-9.-]+", "_", text.lower()).strip("_")


def _figure(
    doc: _Doc, out: Path, name: str, draw: Any, chosen: list[Group], title: str
) -> str | None:
    """Draw one figure into OUT/figures/NAME and add it (None: no data for it)."""
    path = out / FIGURES_DIR / name
    caption = draw(chosen, path, title)
    if caption is not None:
        doc.image(path, f"{FIGURES_DIR}/{name}", caption)
    return caption


def _search_columns(
    experiment: Experiment, model_label: str, entries: list[Group]
) -> list[tuple[str, dict[int, Group]]]:
    """The columns of the searches that use the models of `model_label` (a VAE experiment's
    `[[methods]]`): a header and the group of each latent."""
    columns = []
    for entry in experiment.methods:
        if entry.model != model_label:
            continue
        found: dict[tuple[str, str, int], dict[int, Group]] = {}
        for group in entries:
            if group.label == entry.label and "latent" in group.key:
                key = (group.key["suite"], group.key["task"], group.key["budget"])
                found.setdefault(key, {})[int(group.key["latent"])] = group
        for (suite, task, budget), by_latent in found.items():
            header = f"{entry.label}: {task}"
            if len(entry.suites) > 1:
                header += f" ({suite})"
            if len(entry.budgets) > 1:
                header += f", budget {budget:,}"
            columns.append((header, by_latent))
    return columns


def _vae_section(doc: _Doc, experiment: Experiment, entries: list[Group], out: Path) -> None:
    sources = _Sources()
    rows_by_id = published_rows()
    for model in experiment.models:
        chosen = [g for g in entries if g.label == model.label]
        compare = [rows_by_id[r] for r in model.compare]
        searches = _search_columns(experiment, model.label, entries)
        compared = (r for e in experiment.methods if e.model == model.label for r in e.compare)
        compared_searches = [rows_by_id[r] for r in dict.fromkeys(compared)]
        train = "all" if model.train_programs is None else f"{model.train_programs:,}"
        doc.heading(3, f"{model.label}: {model.epochs} epochs, {train} training programs")
        header = ["latent", "program reconstruction", "execution reconstruction", "training"]
        header += [f"paper: {r.row} {sources.ref(r.id, r.source())}" for r in compare]
        header += [title for title, _ in searches]
        header += [f"paper: {r.row} {sources.ref(r.id, r.source())}" for r in compared_searches]
        header += ["source"]
        table = []
        for group in chosen:
            latent = group.key["latent"]
            if group.status == MISSING:
                row = [str(latent), "missing", "missing", "–"]
            else:
                m = group.metrics
                row = [
                    str(latent),
                    _pct(m["program_accuracy"], m["program_std"], group),
                    _pct(m["execution_accuracy"], m["execution_std"], group),
                    f"{m['wall_time'] / 60:.0f} min",
                ]
            row += [_published(r, latent, 2, 100) + ("%" if r.value(latent) else "")
                    for r in compare]  # fmt: skip
            row += [
                _mean_std(by_latent[latent], 2, sources) if latent in by_latent else "–"
                for _, by_latent in searches
            ]
            row += [_published(r, latent, 2) for r in compared_searches]
            where = group.metrics.get("sources", []) if group.status != MISSING else []
            row.append("; ".join(sources.ref(s, s) if s != "ran" else "ran" for s in where) or "–")
            table.append(row)
        doc.text(
            "Reconstruction on the validation programs at the best epoch (n: trainings)"
            + (
                "; the searches' final return (the evaluation return, mean ± std over seeds) "
                "with the model of that latent size (trained with the entry's first seed):"
                if searches
                else ":"
            )
        )
        doc.table(header, table)
        for group in chosen:
            for curve in group.curves:
                doc.text(f"Latent {group.key['latent']}, per epoch:")
                execution = dict((e, v) for e, v in curve.get("execution", []))
                doc.table(
                    ["epoch", "program reconstruction", "execution reconstruction"],
                    [[str(e), f"{100 * v:.2f}%", _num(100 * execution[e], 2) + "%"
                      if e in execution else "–"] for e, v in curve["points"]],
                )  # fmt: skip
        stem = _file_stem(f"{experiment.name}-{model.label}")
        path = out / FIGURES_DIR / f"{stem}-epochs.png"
        caption = figures.vae_by_epoch(chosen, path, f"{model.label}: reconstruction per epoch")
        if caption:
            doc.image(path, f"{FIGURES_DIR}/{path.name}", caption)
        path = out / FIGURES_DIR / f"{stem}-latent.png"
        reconstruction = [r for r in compare if r.metric in ("program_accuracy",
                                                              "execution_accuracy")]  # fmt: skip
        caption = figures.vae_by_latent(
            chosen, reconstruction, path, f"{model.label}: reconstruction per latent size"
        )
        if caption:
            doc.image(path, f"{FIGURES_DIR}/{path.name}", caption)
    if sources.order:
        doc.text("Sources:")
        doc.items(sources.lines())


def _reconstruction_section(doc: _Doc, experiment: Experiment, entries: list[Group]) -> None:
    sources = _Sources()
    rows_by_id = published_rows()
    for entry in experiment.reconstructions:
        chosen = [g for g in entries if g.label == entry.label]
        compare = [rows_by_id[r] for r in entry.compare]
        how = "encoded and decoded" if entry.method == "encode" else (
            f"CEM, {entry.budget:,} evaluations per target, maximising the {entry.reward} score"
        )  # fmt: skip
        doc.heading(3, f"{entry.label}: {entry.model or 'the shipped model'}, {how}")
        score = "1 − normalised Levenshtein"
        header = ["target length", f"actions: {score}", f"states: {score}", "targets"]
        header += [f"paper: {r.row} {sources.ref(r.id, r.source())}" for r in compare]
        table = []
        for group in chosen:
            length = group.key["length"]
            if group.status == MISSING:
                row = [str(length), "missing", "missing", "–"]
            else:
                m = group.metrics
                seeds = f" ({group.n} of {group.expected} seeds)"
                partial = seeds if group.status == PARTIAL else ""
                row = [
                    str(length),
                    f"{m['action_similarity']:.2f} ± {m['action_std']:.2f}",
                    f"{m['state_similarity']:.2f} ± {m['state_std']:.2f}",
                    f"{m['targets']}{partial}",
                ]
            row += [_published(r, length, 2) for r in compare]
            table.append(row)
        doc.text("Mean ± std over the targets (all seeds):")
        doc.table(header, table)
    if sources.order:
        doc.text("Sources:")
        doc.items(sources.lines())


def _pct(mean: float, std: float, group: Group) -> str:
    n = _seeds_counted(group)
    return f"{100 * mean:.2f}% ± {100 * std:.2f} ({n})"


def _num(value: float | None, digits: int, thousands: bool = False) -> str:
    if value is None or (isinstance(value, float) and math.isnan(value)):
        return "–"
    return f"{value:,.{digits}f}" if thousands else f"{value:.{digits}f}"


def _power(value: int) -> str:
    exponent = math.log10(value)
    return f"1e{int(exponent)}" if exponent.is_integer() else f"{value:,}"


def _seed_text(seeds: tuple[int, ...]) -> str:
    if seeds == tuple(range(seeds[0], seeds[0] + len(seeds))) and len(seeds) > 2:
        return f"{seeds[0]}–{seeds[-1]}"
    return ", ".join(map(str, seeds))


def build_report(
    store: Store, out: str | Path, title: str = "Results", shown_store: str | None = None
) -> list[Path]:
    """Write OUT/results.md, OUT/results.html and OUT/figures/*.png; the files written.
    `shown_store` is how the report names the store (default: its path)."""
    folder = Path(out)
    experiments = store.experiments()
    doc = _Doc()
    doc.heading(1, title)
    doc.text(
        f"Generated by `karel experiment report {shown_store or store.root}` from the results "
        "store; no number here is typed by hand. mean ± std over seeds (population std), n = seeds "
        "behind each entry; `missing`: the store holds no run of that cell; † an imported "
        "summary of runs made before the store existed (the file is named in the sources)."
    )
    if not experiments:
        doc.text("The store holds no experiment files yet (run `karel experiment run FILE`).")
    for experiment in experiments:
        entries = groups(store, experiment)
        doc.heading(2, experiment.title)
        if experiment.description:
            doc.text(experiment.description)
        done = sum(g.status != MISSING for g in entries)
        doc.text(
            f"Experiment file `experiments/{experiment.name}.toml`; {done} of {len(entries)} "
            "table entries have data."
        )
        for note in experiment.notes:
            doc.text(note)
        if experiment.kind == "search":
            _search_section(doc, store, experiment, entries, folder)
        elif experiment.kind == "reconstruction":
            _reconstruction_section(doc, experiment, entries)
        else:
            _vae_section(doc, experiment, entries, folder)
    markdown = folder / MARKDOWN_FILE
    page = folder / HTML_FILE
    atomic_write_text(markdown, doc.markdown())
    atomic_write_text(page, doc.html(title))
    images = [value[0] for kind, value in doc.blocks if kind == "image"]
    return [markdown, page, *images]
