"""Experiment files: a TOML grid of methods × suites × tasks × seeds (× budgets), and its cells.

An experiment file names what to run; every combination is one *cell*: one run of a strategy
(a registered search method, HPRL's trainers included) or one VAE training. A cell's identity
is a hash of everything that defines the run, so the same cell in two experiments is stored
once, and a finished cell is never run again.

Search experiment (`kind = "search"`, the default)::

    name = "lelis-search"
    title = "HC, SHC and CEBS on the lelis suite"
    seeds = "0-7"                 # or a list; each method may override
    suites = ["lelis"]
    tasks = []                    # empty: every task of each suite
    checkpoints = [100, 1000]     # best-so-far columns of the report

    [[methods]]
    label = "HC"                  # how the report names it
    method = "hc"                 # a registered strategy (synth.registry)
    budgets = [1000000]           # one cell per budget (`budget = N` for one)
    config = {}                   # the strategy's Config fields
    compare = ["carvalho2024-hc"] # rows of the published-numbers file shown beside it

A `viper` entry may name `teacher = "LABEL"`, a `drl` entry of the same file: each of its cells
then distils the best policy of that entry's cell of the same suite, task and seed (it runs
first; the cell's config gets `teacher`, the store-relative folder of that run), instead of
training a teacher of its own.

VAE experiment (`kind = "vae"`): `data`, `seeds`, and `[[models]]` entries with `label`,
`latents`, `epochs`, optional `train_programs`, `validation_programs`, `tie_latent` (the
compression layer and the executor's GRU sized like the latent, as in HPRL's code), `preset`
(`karel train-vae --preset`: hprl, the default, leaps or leaps-p; LEAPS's presets size the
GRUs and the executor like the latent, as its one `num_lstm_cell_units` does) and `compare`.
Each training runs on one thread. It may also have `[[methods]]` entries, as a search
experiment's, each with `model = "LABEL"`, a `[[models]]` entry: one search cell per latent
of that entry (and suite, task, budget, seed), whose strategy searches with the model trained
in that entry's cell of that latent and of the entry's first seed (it runs first; the cell's
config gets `model`, the store-relative folder of that model) — HPRL's Table 4 columns of
task returns per latent size. The strategy must take a `model` config field.

Reconstruction experiment (`kind = "reconstruction"`, HPRL's Table 3, `synth.vae.ood`):
`seeds` and `[[models]]` entries with `label`, `model` (a model directory; default the shipped
one), `method` (`encode`: the target's own embedding decoded; `cem`: LEAPS's protocol, the
cross-entropy method with the reconstruction score as the return), `lengths` (default 25, 50,
75, 100), `targets` per length and seed (default 10), `budget` (cem: evaluations per target,
default 2000), `reward` (what cem maximises: `actions`, the default, or `states`) and
`compare`. One cell per (entry, length, seed); a cell's id includes a hash of the model file.
"""

from __future__ import annotations

import dataclasses
import functools
import hashlib
import json
import tomllib
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from karel_lang.config import parse_seeds, validate_config
from karel_lang.errors import KarelError
from synth.vae.shipped import model_directory

__all__ = [
    "Cell",
    "Experiment",
    "MethodEntry",
    "ReconstructionEntry",
    "VaeEntry",
    "cell_id",
    "load_experiment",
    "parse_experiment",
]

KINDS = ("search", "vae", "reconstruction")


@dataclass(frozen=True)
class Cell:
    """One run: what defines it (`params`, hashed into its id) and where it belongs."""

    kind: str  # "search" or "vae"
    params: dict[str, Any]
    label: str  # the method's label in its experiment
    requires: tuple[str, ...] = ()
    """Ids of the cells that must be done before this one starts (a VIPER cell's teacher)."""

    @property
    def id(self) -> str:
        return cell_id(self.kind, self.params)

    @property
    def seed(self) -> int:
        return int(self.params["seed"])

    @property
    def across_seeds(self) -> dict[str, Any]:
        """`params` less what changes from one seed to the next: the seed and, for a cell that
        distils a teacher cell of the grid, that teacher's run (each seed has its own). The
        cells of one table entry are the cells equal in it."""
        kept = {k: v for k, v in self.params.items() if k != "seed"}
        config = kept.get("config")
        if self.requires and isinstance(config, dict) and "teacher" in config:
            kept["config"] = {k: v for k, v in config.items() if k != "teacher"}
        return kept

    def to_json(self) -> dict[str, Any]:
        data = {"kind": self.kind, "params": self.params, "label": self.label, "id": self.id}
        if self.requires:  # (absent otherwise, as in the cells made before it existed)
            data["requires"] = list(self.requires)
        return data

    @classmethod
    def from_json(cls, data: dict[str, Any]) -> Cell:
        return cls(
            str(data["kind"]), dict(data["params"]), str(data.get("label", "")),
            tuple(str(r) for r in data.get("requires", ())),
        )  # fmt: skip


def _search_params(entry: MethodEntry, suite: str, task: str, budget: int, seed: int) -> dict:
    """What defines one search cell (hashed into its id)."""
    return {
        "method": entry.method, "suite": suite, "task": task, "budget": budget, "seed": seed,
        "config": entry.config,
    }  # fmt: skip


def _search_grid(entry: MethodEntry) -> Iterator[dict[str, Any]]:
    """The params of each of the entry's cells: suite, task, budget, seed, in file order."""
    from rl.tasks import task_names

    for suite in entry.suites:
        for task in entry.tasks or tuple(task_names(suite)):
            for budget in entry.budgets:
                for seed in entry.seeds:
                    yield _search_params(entry, suite, task, budget, seed)


def _canonical(value: Any) -> str:
    return json.dumps(value, sort_keys=True, separators=(",", ":"))


def cell_id(kind: str, params: dict[str, Any]) -> str:
    """A readable, unique folder name: the run's main settings and a hash of all of them."""
    digest = hashlib.sha256(_canonical({"kind": kind, **params}).encode()).hexdigest()[:10]
    if kind == "search":
        head = f"{params['method']}_{params['suite']}_{params['task']}_b{params['budget']}"
        if "latent" in params:  # searching a VAE experiment's model of this latent size
            head += f"_z{params['latent']}"
    elif kind == "aggregate":  # an imported summary of several seeds
        head = f"agg_{params['method']}_{params['suite']}_{params['task']}_b{params['budget']}"
        return f"{head}_n{len(params['seeds'])}_{digest}"
    elif kind == "reconstruction":
        head = f"ood_{params['method']}_L{params['length']}"
    else:
        preset = f"{params['preset']}_" if params.get("preset") else ""
        head = f"vae_{preset}z{params['latent']}_e{params['epochs']}"
    return f"{head}_s{params['seed']}_{digest}"


@dataclass(frozen=True)
class MethodEntry:
    """One `[[methods]]` entry of a search experiment."""

    label: str
    method: str
    budgets: tuple[int, ...]
    config: dict[str, Any]
    seeds: tuple[int, ...]
    suites: tuple[str, ...]
    tasks: tuple[str, ...]  # empty: every task of each suite
    compare: tuple[str, ...]
    teacher: str | None = None
    """viper: the label of the drl entry whose cell of the same suite, task and seed trained
    this cell's teacher (that cell runs first; its best policy is distilled)."""
    model: str | None = None
    """In a VAE experiment: the label of the `[[models]]` entry whose models it searches with."""


@dataclass(frozen=True)
class VaeEntry:
    """One `[[models]]` entry of a VAE experiment."""

    label: str
    latents: tuple[int, ...]
    epochs: int
    train_programs: int | None
    validation_programs: int | None
    tie_latent: bool
    seeds: tuple[int, ...]
    compare: tuple[str, ...]
    preset: str = "hprl"


@dataclass(frozen=True)
class ReconstructionEntry:
    """One `[[models]]` entry of a reconstruction experiment (HPRL's Table 3)."""

    label: str
    model: str | None  # a VAE model directory; None: the shipped model
    method: str  # synth.vae.ood.METHODS
    lengths: tuple[int, ...]
    targets: int  # target programs per length and seed
    budget: int | None  # CEM evaluations per target
    reward: str  # what the CEM maximises: actions or states
    seeds: tuple[int, ...]
    compare: tuple[str, ...]


@functools.cache
def _digest(path: str, stamp: int) -> str:
    digest = hashlib.sha256()
    with open(path, "rb") as handle:
        for block in iter(lambda: handle.read(1 << 20), b""):
            digest.update(block)
    return digest.hexdigest()[:12]


def model_digest(directory: str | None) -> str:
    """A short hash of a model directory's `model.pt` (None: the shipped model), so that a
    retrained model makes new cells; "absent" when there is no such file."""
    path = model_directory(directory)
    file = path / "model.pt" if path.is_dir() else path
    if not file.is_file():
        return "absent"
    return _digest(str(file.resolve()), file.stat().st_mtime_ns)


@dataclass(frozen=True)
class Experiment:
    """A parsed experiment file."""

    name: str
    title: str
    description: str
    kind: str
    checkpoints: tuple[int, ...]
    methods: tuple[MethodEntry, ...] = ()
    models: tuple[VaeEntry, ...] = ()
    reconstructions: tuple[ReconstructionEntry, ...] = ()
    data: str | None = None
    source: str = ""  # the file's text, kept with the store
    path: str | None = None
    notes: tuple[str, ...] = field(default=())
    order: int = 0  # where the report puts it (ascending, then by name)

    def _teacher_cell(self, label: str, suite: str, task: str, seed: int) -> Cell:
        """The cell of entry `label` at this suite, task and seed (checked when parsed)."""
        entry = next(e for e in self.methods if e.label == label)
        return Cell("search", _search_params(entry, suite, task, entry.budgets[0], seed), label)

    def _model_cells(self, label: str) -> dict[int, Cell]:
        """The cells of `[[models]]` entry `label` of its first seed, by latent."""
        model = next(m for m in self.models if m.label == label)
        cells = [c for c in self._vae_cells(model) if c.seed == model.seeds[0]]
        return {int(c.params["latent"]): c for c in cells}

    def cells(self) -> Iterator[Cell]:
        """Every cell of the grid, in file order (method, suite, task, budget, seed; a VAE
        experiment's models before the searches that use them)."""
        for model in self.models:
            yield from self._vae_cells(model)
        for entry in self.methods:
            if entry.model is not None:
                yield from self._searches_of_models(entry)
                continue
            for params in _search_grid(entry):
                if entry.teacher is None:
                    yield Cell("search", params, entry.label)
                    continue
                teacher = self._teacher_cell(
                    entry.teacher, params["suite"], params["task"], params["seed"]
                )
                # The path is relative to the store: cells.py resolves it there.
                config = {**entry.config, "teacher": f"cells/{teacher.id}/run"}
                yield Cell(
                    "search", {**params, "config": config}, entry.label, requires=(teacher.id,)
                )
        for target_entry in self.reconstructions:
            digest = model_digest(target_entry.model)
            for length in target_entry.lengths:
                for seed in target_entry.seeds:
                    params = {
                        "model": target_entry.model,
                        "model_digest": digest,
                        "method": target_entry.method,
                        "length": length,
                        "targets": target_entry.targets,
                        "budget": target_entry.budget,
                        "reward": target_entry.reward,
                        "seed": seed,
                    }
                    yield Cell("reconstruction", params, target_entry.label)

    def _vae_cells(self, model: VaeEntry) -> Iterator[Cell]:
        for latent in model.latents:
            for seed in model.seeds:
                params = {
                    "data": self.data,
                    "latent": latent,
                    "compressed": latent if model.tie_latent else None,
                    "executor_hidden": latent if model.tie_latent else None,
                    "epochs": model.epochs,
                    "train_programs": model.train_programs,
                    "validation_programs": model.validation_programs,
                    "seed": seed,
                }
                if model.preset != "hprl":  # (keeps the ids of the cells made before)
                    params["preset"] = model.preset
                yield Cell("vae", params, model.label)

    def _searches_of_models(self, entry: MethodEntry) -> Iterator[Cell]:
        """A VAE experiment's search entry: one cell per latent of its model entry."""
        assert entry.model is not None
        for latent, trained in self._model_cells(entry.model).items():
            # The path is relative to the store: cells.py resolves it there.
            config = {**entry.config, "model": f"cells/{trained.id}/model"}
            for params in _search_grid(entry):
                yield Cell(
                    "search", {**params, "config": config, "latent": latent}, entry.label,
                    requires=(trained.id,),
                )  # fmt: skip


class _Reader:
    """Typed access to one TOML table, with errors that name the file and the key."""

    def __init__(self, where: str, table: dict[str, Any]) -> None:
        self.where = where
        self.table = table

    def fail(self, key: str, message: str) -> KarelError:
        return KarelError(f"{self.where}: {key}: {message}")

    def get(self, key: str, kind: type | tuple[type, ...], default: Any = ...) -> Any:
        if key not in self.table:
            if default is ...:
                raise self.fail(key, "missing")
            return default
        value = self.table[key]
        if isinstance(value, bool) and kind is int:
            raise self.fail(key, f"expected an integer, got {value!r}")
        if not isinstance(value, kind):
            names = kind.__name__ if isinstance(kind, type) else "/".join(k.__name__ for k in kind)
            raise self.fail(key, f"expected {names}, got {value!r}")
        return value

    def seeds(self, key: str, default: tuple[int, ...] | None) -> tuple[int, ...]:
        if key not in self.table:
            if default is None:
                raise self.fail(key, 'missing (e.g. seeds = "0-4")')
            return default
        value = self.table[key]
        if isinstance(value, str):
            return tuple(parse_seeds(value))
        if isinstance(value, int) and not isinstance(value, bool):
            value = [value]
        if not (isinstance(value, list) and value):
            raise self.fail(key, f'expected a string like "0-7" or a list of seeds, got {value!r}')
        if any(not isinstance(v, int) or isinstance(v, bool) or v < 0 for v in value):
            raise self.fail(key, f"seeds are non-negative integers, got {value!r}")
        return tuple(dict.fromkeys(value))

    def strings(self, key: str, default: tuple[str, ...] = ()) -> tuple[str, ...]:
        value = self.get(key, list, list(default))
        if any(not isinstance(v, str) for v in value):
            raise self.fail(key, f"expected a list of strings, got {value!r}")
        return tuple(value)

    def positive_ints(self, key: str) -> tuple[int, ...]:
        value = self.table.get(key)
        if isinstance(value, int) and not isinstance(value, bool):
            value = [value]
        if not isinstance(value, list) or not value:
            raise self.fail(key, f"expected a positive integer or a list of them, got {value!r}")
        if any(not isinstance(v, int) or isinstance(v, bool) or v < 1 for v in value):
            raise self.fail(key, f"expected positive integers, got {value!r}")
        return tuple(value)

    def unknown(self, allowed: set[str]) -> None:
        extra = sorted(set(self.table) - allowed)
        if extra:
            raise KarelError(
                f"{self.where}: unknown key(s) {', '.join(extra)} (allowed: "
                f"{', '.join(sorted(allowed))})"
            )


_TOP_KEYS = {"name", "title", "description", "kind", "seeds", "suites", "tasks", "checkpoints"}
_TOP_KEYS |= {"methods", "models", "data", "notes", "order"}
_METHOD_KEYS = {"label", "method", "budget", "budgets", "config", "seeds", "suites", "tasks"}
_METHOD_KEYS |= {"compare", "teacher", "model"}
_MODEL_KEYS = {"label", "latents", "epochs", "train_programs", "validation_programs"}
_MODEL_KEYS |= {"tie_latent", "seeds", "compare", "preset"}
_RECONSTRUCTION_KEYS = {"label", "model", "method", "lengths", "targets", "budget", "reward"}
_RECONSTRUCTION_KEYS |= {"seeds", "compare"}


def _method(where: str, table: Any, defaults: dict[str, Any]) -> MethodEntry:
    from rl.tasks import task_names
    from synth.registry import get_strategy

    if not isinstance(table, dict):
        raise KarelError(f"{where}: expected a table ([[methods]])")
    read = _Reader(where, table)
    read.unknown(_METHOD_KEYS)
    method = read.get("method", str)
    strategy = get_strategy(method)  # a KarelError with "did you mean" for an unknown name
    if ("budget" in table) == ("budgets" in table):
        raise read.fail("budget", "give exactly one of budget = N or budgets = [N, ...]")
    budgets = read.positive_ints("budget" if "budget" in table else "budgets")
    suites = read.strings("suites", defaults["suites"])
    if not suites:
        raise read.fail("suites", 'name at least one suite (e.g. suites = ["lelis"])')
    tasks = read.strings("tasks", defaults["tasks"])
    for suite in suites:
        names = task_names(suite)  # KarelError for an unknown suite
        for task in tasks:
            if task not in names:
                raise read.fail("tasks", f"{task!r} is not a task of the {suite} suite")
    config = read.get("config", dict, {})
    teacher = _teacher_label(read, method, config)
    model = read.get("model", str, None)
    if model is not None:
        if "model" not in strategy.Config.__dataclass_fields__:
            raise read.fail("model", f"{method} searches no program embedding (no model field)")
        if config.get("model"):
            raise read.fail("model", "give the model entry or config.model, not both")
    try:  # checked now, as a run would check it, so a typo fails before any cell runs
        validate_config(strategy.Config(**config))
    except TypeError as error:
        fields = ", ".join(strategy.Config.__dataclass_fields__)
        raise read.fail("config", f"{error} ({method}'s config fields: {fields})") from None
    except KarelError as error:  # a value out of its documented range
        raise read.fail("config", str(error)) from None
    return MethodEntry(
        label=read.get("label", str, method),
        method=method,
        budgets=budgets,
        config=config,
        seeds=read.seeds("seeds", defaults["seeds"]),
        suites=suites,
        tasks=tasks,
        compare=read.strings("compare"),
        teacher=teacher,
        model=model,
    )


def _teacher_label(read: _Reader, method: str, config: dict[str, Any]) -> str | None:
    """The entry's `teacher` (a label; checked against the other entries by `_check_teachers`)."""
    label = read.get("teacher", str, None)
    if label is None:
        return None
    if method != "viper":
        raise read.fail("teacher", f"only viper entries have a teacher, not {method}")
    if config.get("teacher"):
        raise read.fail("teacher", "give the teacher entry or config.teacher, not both")
    return label


def _check_teachers(where: str, methods: tuple[MethodEntry, ...]) -> None:
    """Every `teacher` names a drl entry of one budget that runs each of its cells' suite,
    task and seed."""
    from rl.tasks import task_names

    by_label = {entry.label: entry for entry in methods}
    for i, entry in enumerate(methods):
        if entry.teacher is None:
            continue
        at = f"{where}: methods[{i}]: teacher"
        teacher = by_label.get(entry.teacher)
        if teacher is None:
            raise KarelError(
                f"{at}: no entry is labelled {entry.teacher!r} (labels: {', '.join(by_label)})"
            )
        if teacher.method != "drl":
            raise KarelError(f"{at}: {entry.teacher!r} is a {teacher.method} entry, not drl")
        if len(teacher.budgets) != 1:
            raise KarelError(f"{at}: {entry.teacher!r} has several budgets; give it one")
        for suite in entry.suites:
            if suite not in teacher.suites:
                raise KarelError(f"{at}: {entry.teacher!r} does not run the {suite} suite")
            tasks = teacher.tasks or tuple(task_names(suite))
            missing = [t for t in entry.tasks or task_names(suite) if t not in tasks]
            if missing:
                raise KarelError(f"{at}: {entry.teacher!r} does not run {', '.join(missing)}")
        seeds = [seed for seed in entry.seeds if seed not in teacher.seeds]
        if seeds:
            raise KarelError(
                f"{at}: {entry.teacher!r} does not run seed(s) {', '.join(map(str, seeds))}"
            )


def _check_models(where: str, models: tuple[VaeEntry, ...], methods: tuple[MethodEntry, ...]):
    """Each search entry of a VAE experiment names one of its `[[models]]` entries, by a label
    that no model entry has."""
    labels = [model.label for model in models]
    for i, entry in enumerate(methods):
        at = f"{where}: methods[{i}]"
        if entry.model is None:
            raise KarelError(f'{at}: model: missing (the [[models]] entry it searches with: '
                             f'{", ".join(map(repr, labels))})')  # fmt: skip
        if entry.model not in labels:
            raise KarelError(
                f"{at}: model: no [[models]] entry is labelled {entry.model!r} "
                f"(labels: {', '.join(map(repr, labels))})"
            )
        if entry.label in labels:
            raise KarelError(f"{at}: label: {entry.label!r} is also a [[models]] entry's label")


def _model(where: str, table: Any, defaults: dict[str, Any]) -> VaeEntry:
    if not isinstance(table, dict):
        raise KarelError(f"{where}: expected a table ([[models]])")
    read = _Reader(where, table)
    read.unknown(_MODEL_KEYS)
    train = read.get("train_programs", int, None)
    validation = read.get("validation_programs", int, None)
    epochs = read.get("epochs", int)
    if epochs < 1:
        raise read.fail("epochs", "must be at least 1")
    from synth.vae.config import PRESETS

    chosen = read.get("preset", str, "hprl")
    if chosen not in PRESETS:
        raise read.fail("preset", f"expected one of {', '.join(PRESETS)}, got {chosen!r}")
    return VaeEntry(
        label=read.get("label", str, "vae"),
        latents=read.positive_ints("latents"),
        epochs=epochs,
        train_programs=train,
        validation_programs=validation,
        tie_latent=read.get("tie_latent", bool, True),
        seeds=read.seeds("seeds", defaults["seeds"]),
        compare=read.strings("compare"),
        preset=chosen,
    )


def _reconstruction(where: str, table: Any, defaults: dict[str, Any]) -> ReconstructionEntry:
    from synth.vae.ood import LENGTHS, METHODS, REWARDS

    if not isinstance(table, dict):
        raise KarelError(f"{where}: expected a table ([[models]])")
    read = _Reader(where, table)
    read.unknown(_RECONSTRUCTION_KEYS)
    method = read.get("method", str, "encode")
    if method not in METHODS:
        raise read.fail("method", f"expected one of {', '.join(METHODS)}, got {method!r}")
    reward = read.get("reward", str, "actions")
    if reward not in REWARDS:
        raise read.fail("reward", f"expected one of {', '.join(REWARDS)}, got {reward!r}")
    lengths = read.positive_ints("lengths") if "lengths" in table else LENGTHS
    targets = read.get("targets", int, 10)
    if targets < 1:
        raise read.fail("targets", "must be at least 1")
    budget = None
    if method == "cem":
        budget = read.positive_ints("budget")[0] if "budget" in table else 2000
    elif "budget" in table:
        raise read.fail("budget", "only the cem method searches (it is evaluations per target)")
    return ReconstructionEntry(
        label=read.get("label", str, method),
        model=read.get("model", str, None),
        method=method,
        lengths=lengths,
        targets=targets,
        budget=budget,
        reward=reward,
        seeds=read.seeds("seeds", defaults["seeds"]),
        compare=read.strings("compare"),
    )


def parse_experiment(text: str, where: str = "<experiment>") -> Experiment:
    """The experiment in TOML `text`; a KarelError names the file and the bad key."""
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as error:
        raise KarelError(f"{where}: not valid TOML: {error}") from None
    read = _Reader(where, data)
    read.unknown(_TOP_KEYS)
    kind = read.get("kind", str, "search")
    if kind not in KINDS:
        raise read.fail("kind", f"expected one of {', '.join(KINDS)}, got {kind!r}")
    name = read.get("name", str)
    if not name or any(not (c.isalnum() or c in "-_.") for c in name):
        raise read.fail("name", f"use letters, digits, '-', '_' or '.', got {name!r}")
    defaults = {
        # Without top-level seeds, every entry gives its own.
        "seeds": read.seeds("seeds", None) if "seeds" in data else None,
        "suites": read.strings("suites"),
        "tasks": read.strings("tasks"),
    }
    checkpoints = read.positive_ints("checkpoints") if "checkpoints" in data else ()
    methods: tuple[MethodEntry, ...] = ()
    models: tuple[VaeEntry, ...] = ()
    reconstructions: tuple[ReconstructionEntry, ...] = ()
    if kind == "search":
        entries = read.get("methods", list)
        methods = tuple(
            _method(f"{where}: methods[{i}]", t, defaults) for i, t in enumerate(entries)
        )
        if not methods:
            raise read.fail("methods", "list at least one [[methods]] entry")
        _check_teachers(where, methods)
        if any(entry.model is not None for entry in methods):
            raise read.fail("methods", 'model = "LABEL" names a [[models]] entry of a kind = '
                            '"vae" experiment')  # fmt: skip
        if "models" in data:
            raise read.fail("models", '[[models]] belongs to kind = "vae" experiments')
    elif kind == "vae":
        entries = read.get("models", list)
        models = tuple(_model(f"{where}: models[{i}]", t, defaults) for i, t in enumerate(entries))
        if not models:
            raise read.fail("models", "list at least one [[models]] entry")
        methods = tuple(
            _method(f"{where}: methods[{i}]", t, defaults)
            for i, t in enumerate(read.get("methods", list, []))
        )
        _check_models(where, models, methods)
    else:
        entries = read.get("models", list)
        reconstructions = tuple(
            _reconstruction(f"{where}: models[{i}]", t, defaults) for i, t in enumerate(entries)
        )
        if not reconstructions:
            raise read.fail("models", "list at least one [[models]] entry")
        if "methods" in data:
            raise read.fail("methods", '[[methods]] belongs to kind = "search" experiments')
    return Experiment(
        name=name,
        title=read.get("title", str, name),
        description=read.get("description", str, "").strip(),
        kind=kind,
        checkpoints=checkpoints,
        methods=methods,
        models=models,
        reconstructions=reconstructions,
        data=read.get("data", str, None) if kind == "vae" else None,
        source=text,
        notes=read.strings("notes"),
        order=read.get("order", int, 0),
    )


def load_experiment(path: str | Path) -> Experiment:
    """Read and check an experiment file."""
    file = Path(path)
    try:
        text = file.read_text(encoding="utf-8")
    except OSError as error:
        raise KarelError(f"{file}: cannot read: {error.strerror}") from None
    except UnicodeDecodeError:
        raise KarelError(f"{file}: not a text file (an experiment file is TOML, UTF-8)") from None
    experiment = parse_experiment(text, str(file))
    if experiment.kind == "vae" and experiment.data is None:
        raise KarelError(f"{file}: data: missing (the dataset folder of `karel dataset`)")
    return dataclasses.replace(experiment, path=str(file))
