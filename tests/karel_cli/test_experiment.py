"""`karel experiment`: a tiny grid on the local backend and on Ray, status and the report."""

from __future__ import annotations

import base64
import json
import os
import shutil
import signal
import socket
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import pytest

from karel_cli import main
from rl.experiments import Store, load_experiment
from rl.experiments.store import hold_cell

TINY = """
name = "tiny"
title = "A tiny grid"
seeds = "0-1"
suites = ["lelis"]
tasks = ["StairClimber", "Maze"]
checkpoints = [10, 100]

[[methods]]
label = "HC"
method = "hc"
budget = 200
compare = ["carvalho2024-hc", "carvalho2024-hc-median"]

[[methods]]
label = "random"
method = "random"
budget = 60
seeds = [0]
"""


def _results(store: Path) -> dict[str, tuple[float, int]]:
    return {
        r["cell"]["id"]: (r["metrics"]["final_return"], r["metrics"]["evaluations"])
        for r in Store(store).done_records()
    }


@pytest.fixture
def grid(tmp_path: Path) -> Path:
    path = tmp_path / "tiny.toml"
    path.write_text(TINY, encoding="utf-8")
    return path


def test_run_status_and_report_on_the_local_backend(grid, tmp_path, capsys) -> None:
    store = tmp_path / "store"
    assert main(["experiment", "status", str(grid), "--store", str(store)]) == 0
    listing = capsys.readouterr()
    assert listing.out.count("missing") == 6 and "0 done" in listing.err
    args = ["experiment", "run", str(grid), "--store", str(store), "--workers", "2"]
    assert main([*args, "--no-progress"]) == 0
    assert "6 cells ran" in capsys.readouterr().err
    assert main(["experiment", "status", str(grid), "--store", str(store), "--summary"]) == 0
    assert "6 done, 0 running, 0 interrupted, 0 missing" in capsys.readouterr().err
    assert main([*args, "--no-progress"]) == 0  # nothing left to run
    assert "0 cells ran" in capsys.readouterr().err
    rows = Store(store).query("SELECT method, task, seed, final_return FROM cells ORDER BY id")
    assert len(rows) == 6 and {r["method"] for r in rows} == {"hc", "random"}
    frame = Store(store).frame()
    assert len(frame) == 6 and set(frame["suite"]) == {"lelis"}

    out = tmp_path / "report"
    assert main(["experiment", "report", str(store), "--out", str(out)]) == 0
    markdown = (out / "results.md").read_text(encoding="utf-8")
    assert "## A tiny grid" in markdown
    assert "paper: HC, final return [1]" in markdown and "(n=2)" in markdown
    assert "Carvalho et al. 2024" in markdown and "ran by the authors" in markdown
    figures = sorted((out / "figures").glob("*.png"))
    assert {f.name for f in figures} >= {"tiny-hc-lelis-200-curves.png",
                                         "tiny-hc-lelis-200-to-solve.png"}  # fmt: skip
    page = (out / "results.html").read_text(encoding="utf-8")
    embedded = page.split("data:image/png;base64,")[1].split("'")[0]
    assert base64.b64decode(embedded)[:8] == b"\x89PNG\r\n\x1a\n"
    assert "figures/" not in page  # the HTML stands alone


# Ray starts its workers at niceness 15 (its `worker_niceness`), so beside the other pytest
# worker they got a sliver of a core: importing the project took 45 s in one instead of 2 s.
RAY_AT_NORMAL_PRIORITY = {"RAY_worker_niceness": "0"}


def test_the_ray_backend_runs_the_same_cells(grid, tmp_path, capsys, monkeypatch) -> None:
    ray = pytest.importorskip("ray", reason="the ray backend needs pip install 'karel-prl[ray]'")
    local, remote = tmp_path / "local", tmp_path / "ray"
    assert main(["experiment", "run", str(grid), "--store", str(local), "--no-progress"]) == 0
    args = ["experiment", "run", str(grid), "--store", str(remote), "--no-progress"]
    held = next(load_experiment(grid).cells())
    capsys.readouterr()
    # Both runs join one local instance (the backend leaves an instance it did not start
    # running): starting Ray and its workers is most of this test's time.
    for name, value in RAY_AT_NORMAL_PRIORITY.items():
        monkeypatch.setenv(name, value)
    ray.init(address="local", num_cpus=2, include_dashboard=False, log_to_driver=False)
    try:
        with hold_cell(Store(remote).cell_dir(held.id)):  # another run holds it: Ray skips it
            assert main([*args, "--backend", "ray", "--workers", "2"]) == 0
        assert f"cell {held.id} skipped: another run is running it" in capsys.readouterr().err
        assert main([*args, "--backend", "ray", "--workers", "2"]) == 0
        assert "1 cells ran; all 6 done" in capsys.readouterr().err
        assert ray.is_initialized()  # neither run shut down the instance it joined
    finally:
        ray.shutdown()
    assert _results(remote) == _results(local) and len(_results(local)) == 6
    record = next(Store(remote).done_records())
    assert record["provenance"]["backend"] == "ray"
    assert json.loads((remote / "cells" / record["cell"]["id"] / "curve.json").read_text())


def test_only_task_and_seed_run_part_of_the_grid(grid, tmp_path, capsys) -> None:
    store = tmp_path / "store"
    args = ["experiment", "run", str(grid), "--store", str(store), "--no-progress"]
    assert main([*args, "--only", "HC", "--task", "Maze"]) == 0
    assert "2 cells ran" in capsys.readouterr().err
    assert {r["cell"]["label"] for r in Store(store).done_records()} == {"HC"}
    assert main(["experiment", "status", str(grid), "--store", str(store), "--summary"]) == 0
    assert "2 done, 0 running, 0 interrupted, 4 missing" in capsys.readouterr().err
    assert main([*args, "--only", "SHC"]) == 2
    assert "not in tiny (it has: HC, random)" in capsys.readouterr().err
    assert main([*args, "--task", "StairClimber", "--seed", "1"]) == 0  # random has seed 0 only
    assert "1 cells ran" in capsys.readouterr().err
    done = {(r["cell"]["params"]["task"], r["cell"]["params"]["seed"])
            for r in Store(store).done_records()}  # fmt: skip
    assert done == {("Maze", 0), ("Maze", 1), ("StairClimber", 1)}
    assert main([*args, "--seed", "7"]) == 2
    assert "--seed 7: not in tiny (it has: 0, 1)" in capsys.readouterr().err


def test_seeds_first_runs_every_entry_and_task_of_a_seed_before_the_next_seed(
    grid, tmp_path, monkeypatch
) -> None:
    import rl.experiments

    orders: list[list[tuple]] = []
    real = rl.experiments.run_cells

    def spy(store, cells, options):
        orders.append([(c.label, c.params["task"], c.params["seed"]) for c in cells])
        return real(store, cells, options)

    monkeypatch.setattr(rl.experiments, "run_cells", spy)
    args = ["experiment", "run", str(grid), "--no-progress", "--workers", "1"]
    assert main([*args, "--store", str(tmp_path / "a")]) == 0
    assert main([*args, "--store", str(tmp_path / "b"), "--seeds-first"]) == 0
    file_order, seeds_first = orders
    assert file_order == [
        ("HC", "StairClimber", 0), ("HC", "StairClimber", 1), ("HC", "Maze", 0),
        ("HC", "Maze", 1), ("random", "StairClimber", 0), ("random", "Maze", 0),
    ]  # fmt: skip
    assert seeds_first == [
        ("HC", "StairClimber", 0), ("HC", "Maze", 0), ("random", "StairClimber", 0),
        ("random", "Maze", 0), ("HC", "StairClimber", 1), ("HC", "Maze", 1),
    ]  # fmt: skip
    assert _results(tmp_path / "a") == _results(tmp_path / "b")


def test_bad_usage_is_refused(grid, tmp_path, capsys) -> None:
    store = str(tmp_path / "store")
    assert main(["experiment", "run", str(grid), "--store", store, "--address", "x:1"]) == 2
    assert "--backend ray" in capsys.readouterr().err
    assert main(["experiment", "run", str(tmp_path / "none.toml"), "--store", store]) == 2
    assert main(["experiment", "report", str(tmp_path / "nothing")]) == 2


@pytest.fixture
def ray_cluster(tmp_path: Path):
    """A one-node Ray cluster started as `ray start --head` is, in its own process group."""
    pytest.importorskip("ray", reason="the ray backend needs pip install 'karel-prl[ray]'")
    with socket.socket() as probe:
        probe.bind(("127.0.0.1", 0))
        port = probe.getsockname()[1]
    # Ray's socket paths must stay short: a fresh folder directly under the system temp dir.
    temp = tempfile.mkdtemp(prefix="ray")
    log = tmp_path / "head.log"
    command = [str(Path(sys.executable).parent / "ray"), "start", "--head", "--block"]
    command += ["--port", str(port), "--num-cpus", "2", "--include-dashboard", "false"]
    command += ["--disable-usage-stats", "--temp-dir", temp]
    with log.open("w") as out:
        head = subprocess.Popen(command, stdout=out, stderr=subprocess.STDOUT,
                                env={**os.environ, **RAY_AT_NORMAL_PRIORITY},
                                start_new_session=True)  # fmt: skip
    try:
        deadline = time.monotonic() + 120
        while "will now block" not in log.read_text(errors="replace"):
            assert head.poll() is None, log.read_text(errors="replace")
            assert time.monotonic() < deadline, "the Ray head did not start in 2 minutes"
            time.sleep(0.5)
        yield f"127.0.0.1:{port}"
    finally:
        os.killpg(head.pid, signal.SIGKILL)
        head.wait()
        shutil.rmtree(temp, ignore_errors=True)


def test_the_ray_backend_runs_on_a_cluster_by_address(grid, tmp_path, ray_cluster) -> None:
    local, remote = tmp_path / "local", tmp_path / "cluster"
    assert main(["experiment", "run", str(grid), "--store", str(local), "--no-progress"]) == 0
    args = ["experiment", "run", str(grid), "--store", str(remote), "--no-progress"]
    assert main([*args, "--backend", "ray", "--address", ray_cluster]) == 0
    assert _results(remote) == _results(local) and len(_results(local)) == 6
    assert {r["provenance"]["backend"] for r in Store(remote).done_records()} == {"ray"}


LONG = """
name = "long"
seeds = [0, 1]
suites = ["lelis"]
tasks = ["DoorKey"]

[[methods]]
label = "HC"
method = "hc"
budget = 1000000
"""


def _sigint_ignored() -> None:
    """`preexec_fn`: start the command with SIGINT ignored, as a shell without job control
    (a script's `karel ... &`) starts a background command; Python then installs no
    KeyboardInterrupt handler of its own."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)


def _sigint_as_in_a_terminal() -> None:
    """`preexec_fn`: SIGINT's default, as a terminal's foreground job has it, however the tests
    were launched."""
    signal.signal(signal.SIGINT, signal.SIG_DFL)


@pytest.mark.parametrize(
    ("signum", "start"),
    [
        (signal.SIGINT, _sigint_as_in_a_terminal),
        (signal.SIGINT, _sigint_ignored),
        (signal.SIGTERM, _sigint_as_in_a_terminal),
    ],
)
def test_a_signal_to_the_driver_alone_checkpoints_the_running_cell_and_stops(
    tmp_path, signum, start
) -> None:
    """`kill -INT PID` or `kill -TERM PID` of `karel experiment run` (not of its process
    group, as a terminal's Ctrl-C would), also when the command inherited SIGINT ignored: the
    running cell saves a checkpoint, the queued one never starts, and the command ends with
    128 + signal."""
    from rl.experiments import CellState, load_experiment

    path = tmp_path / "long.toml"
    path.write_text(LONG, encoding="utf-8")
    store = tmp_path / "store"
    command = [sys.executable, "-m", "karel_cli", "experiment", "run", str(path)]
    command += ["--store", str(store), "--workers", "1", "--no-progress"]
    driver = subprocess.Popen(command, stderr=subprocess.PIPE, text=True,
                              preexec_fn=start)  # fmt: skip
    cells = list(load_experiment(path).cells())
    checkpoint = Store(store).cell_dir(cells[0].id) / "run" / "checkpoint.json"
    deadline = time.monotonic() + 180
    while not checkpoint.exists() and driver.poll() is None and time.monotonic() < deadline:
        time.sleep(0.2)
    assert checkpoint.exists(), "the first cell never started"
    os.kill(driver.pid, signum)
    try:  # generous: the worker finishes its step first, and the 2 cores may be shared
        _, err = driver.communicate(timeout=180)
    except subprocess.TimeoutExpired:
        driver.kill()
        pytest.fail("the driver did not stop within 180 s of the signal")
    assert driver.returncode == 128 + signum, err
    states = [Store(store).state(cell) for cell in cells]
    assert states == [CellState.INTERRUPTED, CellState.MISSING]
