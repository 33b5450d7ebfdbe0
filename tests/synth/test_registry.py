"""The strategy registry: lazy name → "module:Class" table, scoped registries, entry points."""

from __future__ import annotations

import subprocess
import sys
import textwrap
from dataclasses import dataclass
from pathlib import Path

import pytest

from karel_lang.config import option
from karel_lang.errors import KarelError
from synth.api import Strategy
from synth.registry import (
    BUILTIN_STRATEGIES,
    StrategyRegistry,
    get_strategy,
    register_strategy,
    scoped_registry,
    strategy_names,
)


class _Toy(Strategy):
    name = "toy-registry"

    @dataclass(frozen=True)
    class Config:
        width: int = option(3, "a field")

    def start(self) -> None:
        pass

    def step(self) -> None:
        pass


def test_listing_names_imports_no_strategy_module() -> None:
    code = (
        "import sys; from synth.registry import strategy_names; names = strategy_names(); "
        "assert 'hc' in names and 'cem' in names, names; "
        "loaded = [m for m in ('synth.hill_climbing', 'synth.latent_search', "
        "'synth.random_search') if m in sys.modules]; assert not loaded, loaded"
    )
    subprocess.run([sys.executable, "-c", code], check=True)


@pytest.mark.parametrize("name", sorted(BUILTIN_STRATEGIES))
def test_every_builtin_loads_a_class_of_its_name(name: str) -> None:
    cls = get_strategy(name)
    assert issubclass(cls, Strategy) and cls.name == name


def test_scoped_registrations_end_with_the_scope() -> None:
    with scoped_registry():
        register_strategy(_Toy)
        assert get_strategy("toy-registry") is _Toy
        assert "toy-registry" in strategy_names()
    assert "toy-registry" not in strategy_names()
    with pytest.raises(KarelError, match="unknown search method 'toy-registry'"):
        get_strategy("toy-registry")


def test_a_name_cannot_be_taken_twice() -> None:
    registry = StrategyRegistry()
    registry.register(_Toy)
    registry.register(_Toy)  # the same class again is fine

    class Other(_Toy):
        pass

    with pytest.raises(ValueError, match="already registered"):
        registry.register(Other)
    with pytest.raises(ValueError, match="already registered"):
        registry.add("hc", "somewhere:Else")


def test_entries_that_do_not_load_get_a_clear_error() -> None:
    registry = StrategyRegistry(
        {"gone": "no_such_module:Thing", "misnamed": "synth.hill_climbing:HillClimbing"}
    )
    with pytest.raises(KarelError, match="'gone' points at no_such_module:Thing"):
        registry.get("gone")
    with pytest.raises(TypeError, match="registered as 'misnamed' but its `name` is 'hc'"):
        registry.get("misnamed")


def test_unknown_name_suggests_the_closest() -> None:
    with pytest.raises(KarelError, match="did you mean 'cebs'"):
        get_strategy("cbs")


PLUGIN = """
    from dataclasses import dataclass

    from karel_lang.config import option
    from karel_lang.samplers import LelisSampler
    from synth.api import Strategy


    class Sampler(Strategy):
        name = "plugin-sampler"

        @dataclass(frozen=True)
        class Config:
            batch: int = option(20, "programs per step")

        def start(self):
            self.sampler = LelisSampler(seed=self.rng)

        def step(self):
            for program in self.sampler.programs(self.config.batch):
                self.evaluate(program)
"""


def test_a_user_package_adds_a_method_through_the_entry_point_group(tmp_path: Path) -> None:
    (tmp_path / "user_plugin.py").write_text(textwrap.dedent(PLUGIN), encoding="utf-8")
    info = tmp_path / "user_plugin-0.1.dist-info"
    info.mkdir()
    (info / "METADATA").write_text("Metadata-Version: 2.1\nName: user-plugin\nVersion: 0.1\n")
    (info / "entry_points.txt").write_text(
        "[karel_prl.strategies]\nplugin-sampler = user_plugin:Sampler\n"
    )
    out = tmp_path / "run"
    done = subprocess.run(
        [sys.executable, "-m", "karel_cli", "search", "--task", "StairClimber", "--suite",
         "lelis", "--method", "plugin-sampler", "--batch", "7", "--budget", "50", "--seed",
         "0", "--out", str(out), "--no-progress"],
        env={"PYTHONPATH": str(tmp_path), "PATH": ""},
        capture_output=True, text=True, check=False,
    )  # fmt: skip
    assert done.returncode == 0, done.stderr
    assert (out / "result.json").is_file()
    assert '"method": "plugin-sampler"' in (out / "result.json").read_text()
