"""Dataset statistics (`karel dataset-stats`): what the paper's Table 7 and appendix report.

The paper's appendix table gives the share of programs containing each of IFELSE, IF, WHILE
and REPEAT (41% / 47% / 54% / 22% in HPRL's dataset); we add the program length (tokens) and
demonstration length (states) distributions and, for our own datasets, the generator's counts.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from synth.dataset.loader import ProgramDataset

__all__ = [
    "CONSTRUCTS",
    "PAPER_CONTAINS",
    "DatasetStats",
    "Distribution",
    "dataset_stats",
    "format_stats",
]

CONSTRUCTS = ("IFELSE", "IF", "WHILE", "REPEAT")
"""The tokens whose presence the paper counts (IF and IFELSE are different tokens)."""

PAPER_CONTAINS = {"IFELSE": 0.41, "IF": 0.47, "WHILE": 0.54, "REPEAT": 0.22}
"""HPRL paper, appendix Table 7: share of programs containing each token."""

_TOKEN_BINS = (5, 10, 15, 20, 25, 30, 35, 40, 1000)
_STATE_BINS = (2, 6, 11, 21, 31, 41, 51, 1000)


@dataclass(frozen=True, slots=True)
class Distribution:
    """Summary of a list of whole numbers, with a histogram over fixed bins."""

    count: int
    mean: float
    std: float
    minimum: int
    median: float
    p90: float
    maximum: int
    histogram: tuple[tuple[int, int, int], ...]
    """(low, high, count) per bin `low <= x < high`."""

    @classmethod
    def of(cls, values: np.ndarray, bins: tuple[int, ...]) -> Distribution:
        values = np.asarray(values, dtype=np.int64).reshape(-1)
        if values.size == 0:
            return cls(0, 0.0, 0.0, 0, 0.0, 0.0, 0, ())
        counts, _ = np.histogram(values, bins=np.array(bins))
        edges = zip(bins[:-1], bins[1:], counts, strict=True)
        rows = tuple((int(low), int(high), int(count)) for low, high, count in edges)
        return cls(
            count=int(values.size),
            mean=float(values.mean()),
            std=float(values.std()),
            minimum=int(values.min()),
            median=float(np.median(values)),
            p90=float(np.percentile(values, 90)),
            maximum=int(values.max()),
            histogram=rows,
        )

    def to_json(self) -> dict[str, Any]:
        return {
            "count": self.count,
            "mean": self.mean,
            "std": self.std,
            "min": self.minimum,
            "median": self.median,
            "p90": self.p90,
            "max": self.maximum,
            "histogram": [list(row) for row in self.histogram],
        }


@dataclass(frozen=True, slots=True)
class DatasetStats:
    """The statistics of one dataset."""

    directory: str
    layout: str
    programs: int
    contains: dict[str, float]
    """Share of programs containing each of `CONSTRUCTS`."""
    tokens: Distribution
    """Tokens per program."""
    demo_states: Distribution
    """States per demonstration (start state included), over all demonstrations."""
    generator: dict[str, Any] | None
    """Our manifest's counts (candidates sampled, rejections, ...); None for other layouts."""

    def to_json(self) -> dict[str, Any]:
        return {
            "directory": self.directory,
            "layout": self.layout,
            "programs": self.programs,
            "contains": dict(self.contains),
            "paper_contains": dict(PAPER_CONTAINS),
            "tokens": self.tokens.to_json(),
            "demo_states": self.demo_states.to_json(),
            "generator": self.generator,
        }


def dataset_stats(dataset: ProgramDataset) -> DatasetStats:
    """Compute the statistics of `dataset` (reads only its index for our layout)."""
    ids = {name: dataset.vocab.id_of(name) for name in CONSTRUCTS}
    counts = dict.fromkeys(CONSTRUCTS, 0)
    for index in range(len(dataset)):
        present = set(dataset.tokens(index).tolist())
        for name, token in ids.items():
            counts[name] += token in present
    total = max(len(dataset), 1)
    lengths = dataset.demo_lengths()
    states = lengths[lengths > 0]
    manifest = dataset.manifest
    return DatasetStats(
        directory=str(dataset.directory),
        layout=dataset.layout,
        programs=len(dataset),
        contains={name: counts[name] / total for name in CONSTRUCTS},
        tokens=Distribution.of(dataset.token_lengths(), _TOKEN_BINS),
        demo_states=Distribution.of(states, _STATE_BINS),
        generator=None if manifest is None else manifest.get("counts"),
    )


def _histogram(title: str, distribution: Distribution) -> list[str]:
    lines = [
        f"{title}: mean {distribution.mean:.2f} ± {distribution.std:.2f}, min "
        f"{distribution.minimum}, median {distribution.median:g}, p90 {distribution.p90:g}, "
        f"max {distribution.maximum}"
    ]
    total = max(distribution.count, 1)
    for low, high, count in distribution.histogram:
        span = f"{low}+" if high >= 1000 else f"{low}-{high - 1}"
        bar = "#" * round(40 * count / total)
        lines.append(f"  {span:>7} {count:>9} {100 * count / total:6.2f}%  {bar}")
    return lines


def format_stats(stats: DatasetStats) -> str:
    """The statistics as the table `karel dataset-stats` prints."""
    lines = [
        f"dataset {stats.directory} ({stats.layout}): {stats.programs} programs",
        "",
        f"{'contains':<10}{'ours':>8}{'paper':>8}",
    ]
    for name in CONSTRUCTS:
        lines.append(
            f"{name:<10}{100 * stats.contains[name]:>7.1f}%{100 * PAPER_CONTAINS[name]:>7.0f}%"
        )
    lines += ["", *_histogram("tokens per program", stats.tokens)]
    lines += ["", *_histogram("states per demonstration", stats.demo_states)]
    if stats.generator:
        counts = stats.generator
        lines += ["", f"generator: {counts.get('candidates', 0)} programs sampled"]
        for reason, count in sorted(counts.get("rejections", {}).items()):
            lines.append(f"  rejected {reason:<12}{count:>10}")
        for key in ("duplicates_across_chunks", "beyond_n", "tries"):
            if key in counts:
                lines.append(f"  {key.replace('_', ' '):<21}{counts[key]:>10}")
    return "\n".join(lines) + "\n"
