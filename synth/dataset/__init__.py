"""HPRL's program dataset (SPEC §4): generation, the HDF5 files, and a numpy loader.

- `generate_dataset` (`karel dataset`): sample programs with the dataset sampler, apply HPRL's
  rewrite and filter rules, record 10 demonstrations per program with the compiled
  interpreter, and write chunked, resumable HDF5 files in the reference layout.
- `open_dataset`: read our directories and the published LEAPS / HPRL ones, and batch from
  them with numpy (no PyTorch needed).
- `dataset_stats` (`karel dataset-stats`): the construct shares, length and demonstration
  statistics the paper reports.
"""

from synth.dataset.config import DatasetConfig, UnchangedRule
from synth.dataset.demos import Demonstrations, DemoRecorder
from synth.dataset.generate import (
    ChunkSummary,
    GenerationResult,
    generate_chunk,
    generate_dataset,
)
from synth.dataset.loader import NOOP_ACTION, Batch, Example, ProgramDataset, open_dataset
from synth.dataset.reference import ReferenceRun, reference_record, reference_run
from synth.dataset.rules import (
    Rejection,
    cancel_contradictions,
    has_forbidden_body,
    has_repeat,
    longest_repeat,
)
from synth.dataset.stats import PAPER_CONTAINS, DatasetStats, dataset_stats, format_stats
from synth.dataset.worlds import WorldStream, random_start_states

__all__ = [
    "NOOP_ACTION",
    "PAPER_CONTAINS",
    "Batch",
    "ChunkSummary",
    "DatasetConfig",
    "DatasetStats",
    "DemoRecorder",
    "Demonstrations",
    "Example",
    "GenerationResult",
    "ProgramDataset",
    "ReferenceRun",
    "Rejection",
    "UnchangedRule",
    "WorldStream",
    "cancel_contradictions",
    "dataset_stats",
    "format_stats",
    "generate_chunk",
    "generate_dataset",
    "has_forbidden_body",
    "has_repeat",
    "longest_repeat",
    "open_dataset",
    "random_start_states",
    "reference_record",
    "reference_run",
]
