"""Experiment grids, the results store and the report (`karel experiment`).

- `spec`: experiment files (TOML) and their cells;
- `store`: one folder per cell, an SQLite index;
- `cells`: running one cell (resumable, atomic, with provenance);
- `backends`: a local process pool or Ray tasks;
- `summary`, `report`, `figures`: tables (next to `published.toml`) and figures;
- `importer`: results measured before the store existed.

Cells run strategies through the strategy registry (`synth.registry`), so HPRL's trainers
(`hprl-ppo`, `hprl-sac`) and any plug-in method take part without this package naming them.
The report (`rl.experiments.report.build_report`) is not imported here, so running cells
never loads matplotlib.
"""

from rl.experiments.backends import RunOptions, run_cells
from rl.experiments.spec import Cell, Experiment, load_experiment, parse_experiment
from rl.experiments.store import CellState, Store

__all__ = [
    "Cell",
    "CellState",
    "Experiment",
    "RunOptions",
    "Store",
    "load_experiment",
    "parse_experiment",
    "run_cells",
]
