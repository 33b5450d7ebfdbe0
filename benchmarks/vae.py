"""Throughput of the program VAE: training steps (programs/s), old pass against new, and decoding.

    .venv/bin/python benchmarks/vae.py [--data DIR | --programs 1024] [--batch 256]
        [--warmup 2] [--repeats 8] [--threads 1 2] [--latent 64] [--seed 0]
        [--hprl-repo PATH] [--json PATH]

Training rows time whole optimizer steps (batch assembly from the in-memory `DemoSet`, forward,
backward, Adam) at `--batch` programs per step, with the executor on the demonstrations
(SPEC §5, the shipped setting), all in this one process:

1. **before**: the reference pass (`batch_losses(reference=True)`: `ProgramVAE.forward`, what
   training ran before the fast pass existed) with glibc's default allocator settings, on one
   thread, with one state row per step as batches had then (contiguous, repeated states
   included); its repeats run first, because the allocator setting cannot be undone;
2. then `synth.vae.memory.retain_freed_memory()`, and, interleaved round by round so that the
   machine's load falls on all of them alike: the reference pass again (the allocator's share
   of the gain), the fast pass (`synth.vae.forcing`, what `karel train-vae` runs) with each
   `--threads` count of intra-op threads, and the split step (`--split-step`: the executor's
   part on a second Python thread, one intra-op thread each).

Each variant trains its own copy of the same initial model on the same sequence of batches.
After `--warmup` untimed steps, the medians of `--repeats` steps give CPU seconds
(`time.process_time`, all threads) and wall seconds (`time.perf_counter`) per step; programs/s
is the batch size over the median wall time, and the speed-up column compares CPU time with
the "before" row. On a machine shared with other jobs the wall times are the noisier ones.

`--hprl-repo PATH` (a checkout of NTURobotLearningLab/HPRL) also times HPRL's own training
step (`benchmarks/hprl_vae_step.py`: `SupervisedModel._run_batch` with its L30 run script's
settings, in a subprocess since its packages `rl` and `pretrain` clash with this project's
names) on the variants' first batch, written in its loader's layout; its loss is its own
(its executor runs all 99 steps of `max_demo_length`, stepping its own Karel world), so only
the times compare. If it cannot run, the row says why.

Reading rows time `load_splits`'s work on the train split (CPU seconds, median of 3): as
arrays from the chunks' packed index (what it does now) and one example at a time (before).

Decoding rows time greedy masked decoding of random latents (populations of 64 and 1000, as
the latent searches use). Data: `--data DIR` (a `karel dataset` directory, its train split) or,
by default, a fresh `--programs`-program dataset generated into a temporary directory with
`karel dataset`'s defaults.
"""

from __future__ import annotations

import argparse
import contextlib
import dataclasses
import json
import os
import platform
import statistics
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import torch

from synth.dataset import DatasetConfig, generate_dataset
from synth.dataset.loader import open_dataset
from synth.vae.config import ModelConfig, TrainConfig
from synth.vae.data import DemoSet, demo_set_from_dataset, load_splits, one_hot_states
from synth.vae.decode import decode_latents
from synth.vae.memory import retain_freed_memory
from synth.vae.model import ProgramVAE
from synth.vae.parallel import GradientShards, gradient_shards
from synth.vae.train import batch_losses, step_gradients


@dataclass
class Variant:
    """One way of running the training step, with its own model, optimizer and timings."""

    label: str
    reference: bool
    threads: int
    split: bool
    model: ProgramVAE
    optimizer: torch.optim.Optimizer
    generator: torch.Generator
    shards: GradientShards | None = None
    step: int = 0
    cpu: list[float] = field(default_factory=list)
    wall: list[float] = field(default_factory=list)
    build: list[float] = field(default_factory=list)


def _variant(
    label: str, reference: bool, threads: int, model_config: ModelConfig, seed: int,
    split: bool = False,
) -> Variant:  # fmt: skip
    torch.manual_seed(seed)
    model = ProgramVAE(model_config)
    model.train()
    optimizer = torch.optim.Adam(model.parameters(), lr=1e-3)
    generator = torch.Generator().manual_seed(seed)
    return Variant(label, reference, threads, split, model, optimizer, generator)


def _run_step(
    variant: Variant, data: DemoSet, order: np.ndarray, config: TrainConfig, timed: bool
) -> None:
    size = config.batch_size
    start = (variant.step * size) % max(1, len(data) - size + 1)
    rows = order[start : start + size]
    torch.set_num_threads(variant.threads)
    cpu, wall = time.process_time(), time.perf_counter()
    if variant.shards is not None:
        helpers = _helper_cpu_seconds(variant.shards)
        part = variant.shards.rows(rows)
        mine = data.batch(part, demos=config.uses_executor) if part.size else None
        built = time.perf_counter()
        variant.optimizer.zero_grad(set_to_none=True)
        # No rows ahead: every rank builds its slice inside the timed step, as the rows above.
        variant.shards.step(variant.model, rows, None, mine, variant.generator)
        variant.optimizer.step()
        if timed:
            variant.cpu.append(
                time.process_time() - cpu + _helper_cpu_seconds(variant.shards) - helpers
            )
            variant.wall.append(time.perf_counter() - wall)
            variant.build.append(built - wall)
        variant.step += 1
        return
    batch = data.batch(rows, demos=config.uses_executor)
    if variant.label.startswith("before") and batch.demos is not None:
        # Before, every step's state had its own row (the CNN saw repeated states again).
        every = batch.demos["states"][batch.demos["state_index"]].contiguous()
        rest = {k: v for k, v in batch.demos.items() if k != "state_index"}
        batch = dataclasses.replace(batch, demos={**rest, "states": every})
    built = time.perf_counter()
    variant.optimizer.zero_grad(set_to_none=True)
    if variant.reference:
        batch_losses(
            variant.model, batch, config, variant.generator, reference=True
        ).total.backward()
    else:
        step_gradients(variant.model, batch, config, variant.generator, split=variant.split)
    variant.optimizer.step()
    if timed:
        variant.cpu.append(time.process_time() - cpu)
        variant.wall.append(time.perf_counter() - wall)
        variant.build.append(built - wall)
    variant.step += 1


def _helper_cpu_seconds(shards: GradientShards) -> float:
    """User + system CPU seconds of the helper processes so far (Linux: /proc/PID/stat)."""
    ticks = os.sysconf("SC_CLK_TCK")
    total = 0.0
    for pid in shards.helper_pids:
        fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
        total += (int(fields[11]) + int(fields[12])) / ticks  # utime, stime
    return total


def _summary(variant: Variant, batch_size: int) -> dict[str, Any]:
    wall = statistics.median(variant.wall)
    return {
        "operation": variant.label,
        "threads": variant.threads,
        "cpu_seconds_per_step": statistics.median(variant.cpu),
        "wall_seconds_per_step": wall,
        "programs_per_second": batch_size / wall,
        "programs_per_cpu_second": batch_size / statistics.median(variant.cpu),
        "batch_share": statistics.median(variant.build) / wall,
        "repeats": len(variant.cpu),
    }


def training_rows(
    data: DemoSet, model_config: ModelConfig, config: TrainConfig, *, warmup: int, repeats: int,
    threads: list[int], seed: int, directory: str, processes: list[int],
) -> list[dict[str, Any]]:  # fmt: skip
    """The training rows (see the module docstring), in table order."""
    order = np.random.default_rng(seed).permutation(len(data))
    before = _variant("before: reference pass, default allocator", True, 1, model_config, seed)
    for step in range(warmup + repeats):
        _run_step(before, data, order, config, timed=step >= warmup)
    retained = retain_freed_memory()
    after = [_variant("reference pass, freed memory kept", True, 1, model_config, seed)]
    after += [
        _variant(f"fast pass, freed memory kept, {n} thread{'s' * (n > 1)}", False, n,
                 model_config, seed)
        for n in threads
    ]  # fmt: skip
    after.append(_variant("fast pass, split step (two threads of 1)", False, 1, model_config,
                          seed, split=True))  # fmt: skip
    with contextlib.ExitStack() as stack:
        for count in processes:
            variant = _variant(f"fast pass, {count} data-parallel processes of 1 thread", False,
                               1, model_config, seed)  # fmt: skip
            parallel = dataclasses.replace(config, processes=count)
            variant.shards = stack.enter_context(
                gradient_shards(data, directory, model_config, parallel)
            )
            after.append(variant)
        for step in range(warmup + repeats):
            for variant in after:
                _run_step(variant, data, order, config, timed=step >= warmup)
    rows = [_summary(v, config.batch_size) for v in (before, *after)]
    base = rows[0]["cpu_seconds_per_step"]
    base_wall = rows[0]["wall_seconds_per_step"]
    for row in rows:
        row["cpu_speedup"] = base / row["cpu_seconds_per_step"]
        row["wall_speedup"] = base_wall / row["wall_seconds_per_step"]
        row["allocator_setting_applied"] = retained if row is not rows[0] else False
    return rows


def hprl_batch(data: DemoSet, rows: np.ndarray, path: Path) -> None:
    """Programs `rows` in the layout HPRL's trainer feeds its step (its `ProgramDataset`):
    tokens padded to 41 with `<pad>`, their mask, each demonstration's start state
    (B, D, 1, C, H, W), actions padded to 99 with the no-op 5, and their counts (an empty
    demonstration counts one no-op, as its loader makes it)."""
    demos = data.demos_per_program
    programs = data.tokens[rows, :41].astype(np.int64)
    first = data.first[rows].ravel()
    walls = data.walls[rows].reshape(-1, *data.shape)
    starts = one_hot_states(walls, data.markers[first], data.agent[first].astype(np.intp))
    starts = np.ascontiguousarray(starts).reshape(rows.size, demos, 1, *starts.shape[1:])
    actions = np.full((rows.size, demos, 99), 5, np.int16)
    counts = np.zeros((rows.size, demos), np.int16)
    for i, row in enumerate(rows.tolist()):
        for demo, taken in enumerate(data.demo_actions(row)):
            actions[i, demo, : taken.size] = taken
            counts[i, demo] = max(1, taken.size)
    np.savez(path, programs=programs, trg_mask=(programs != data.vocab.pad_id)[:, :, None],
             s_h=starts, a_h=actions, a_h_len=counts)  # fmt: skip


def hprl_step(repo: str, batch_file: Path, repeats: int, seed: int) -> dict[str, Any]:
    """HPRL's own training step on the batch in `batch_file` (a subprocess)."""
    script = Path(__file__).with_name("hprl_vae_step.py")
    command = [
        sys.executable, str(script), "--repo", repo, "--batch", str(batch_file),
        "--repeats", str(repeats), "--seed", str(seed),
    ]  # fmt: skip
    done = subprocess.run(command, capture_output=True, text=True, check=False)
    lines = [line for line in done.stdout.splitlines() if line.startswith("{")]
    if done.returncode != 0 or not lines:
        tail = (done.stderr or done.stdout).strip().splitlines()[-12:]
        return {"ran": False, "error": "\n".join(tail)}
    result: dict[str, Any] = json.loads(lines[-1])
    return result


def reading_rows(directory: str, repeats: int) -> list[dict[str, Any]]:
    """CPU seconds to read the train split into a `DemoSet`: as arrays from the chunks
    (`ProgramDataset.state_sequences`, what `load_splits` does) and one example at a time
    (the path of the reference layouts, and of this layout before), medians of `repeats`."""
    dataset = open_dataset(directory, token_limit=41)
    indices = dataset.split("train")
    rows = []
    for label, arrays in (("as arrays (state_sequences)", True), ("one example at a time", False)):
        times = []
        for _ in range(repeats):
            fresh = open_dataset(directory, token_limit=41)  # no chunk cached from before
            if not arrays:
                fresh.state_sequences = lambda indices: None  # type: ignore[method-assign]
            began = time.process_time()
            demo_set_from_dataset(fresh, indices)
            times.append(time.process_time() - began)
        seconds = statistics.median(times)
        rows.append(
            {
                "operation": f"read the train split {label}",
                "programs": len(indices),
                "cpu_seconds": seconds,
                "programs_per_cpu_second": len(indices) / seconds,
            }
        )
    del dataset
    return rows


def decoding_rate(model: ProgramVAE, population: int, repeats: int, seed: int) -> float:
    """Median programs/s of greedy masked decoding of `population` random latents."""
    rng = np.random.default_rng(seed)
    times = []
    for _ in range(repeats):
        latents = rng.standard_normal((population, model.config.latent))
        began = time.perf_counter()
        decode_latents(model, latents).programs()
        times.append(time.perf_counter() - began)
    return population / statistics.median(times)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--data", help="dataset directory (default: generate --programs)")
    parser.add_argument("--programs", type=int, default=1024, help="programs to generate")
    parser.add_argument("--batch", type=int, default=256, help="programs per training step")
    parser.add_argument("--warmup", type=int, default=2, help="untimed steps first")
    parser.add_argument("--repeats", type=int, default=8, help="timed steps per variant")
    parser.add_argument(
        "--threads", type=int, nargs="+", default=[1, 2], help="torch threads of the fast rows"
    )
    parser.add_argument(
        "--processes", type=int, nargs="*", default=[2],
        help="data-parallel rows: training processes of one thread each (none: no such row)",
    )  # fmt: skip
    parser.add_argument("--latent", type=int, default=64, help="latent size")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--hprl-repo", metavar="PATH", help="also time HPRL's training step")
    parser.add_argument("--hprl-repeats", type=int, default=2, help="timed steps of HPRL's trainer")
    parser.add_argument("--json", metavar="PATH", help="also write the results as JSON")
    args = parser.parse_args(argv)

    with tempfile.TemporaryDirectory() as scratch:
        directory = args.data
        generated = None
        if directory is None:
            directory = scratch
            began = time.perf_counter()
            generate_dataset(
                DatasetConfig(n=args.programs, seed=args.seed, chunk_size=args.programs),
                directory, progress=False,
            )  # fmt: skip
            generated = time.perf_counter() - began
        began = time.perf_counter()
        data = load_splits(directory).train
        loaded = time.perf_counter() - began
        reading = reading_rows(directory, 3)
        reference = None
        if args.hprl_repo:
            batch_file = Path(scratch) / "hprl-batch.npz"
            first = np.random.default_rng(args.seed).permutation(len(data))[: args.batch]
            hprl_batch(data, first, batch_file)
            reference = hprl_step(args.hprl_repo, batch_file, args.hprl_repeats, args.seed)
        model_config = ModelConfig(latent=args.latent)
        config = TrainConfig(batch_size=args.batch)
        # Inside the `with`: the data-parallel helpers read the train split from the directory.
        rows = training_rows(
            data, model_config, config, warmup=args.warmup, repeats=args.repeats,
            threads=args.threads, seed=args.seed, directory=directory,
            processes=[n for n in args.processes if n > 1],
        )  # fmt: skip

    torch.set_num_threads(1)
    torch.manual_seed(args.seed)
    model = ProgramVAE(model_config)
    decoding = [
        {"population": n, "programs_per_second": decoding_rate(model, n, 5, args.seed)}
        for n in (64, 1000)
    ]

    states = float(data.states.mean())
    print(
        f"data: {len(data)} training programs, mean {data.lengths.mean():.1f} tokens, "
        f"{data.demos_per_program} demos of mean {states:.1f} states"
        + (f" (generated in {generated:.1f} s)" if generated is not None else "")
        + f", read into memory in {loaded:.1f} s; medians of {args.repeats} steps of "
        f"{args.batch} programs"
    )
    print(
        f"{'training step (with the executor)':<56} {'CPU s':>7} {'wall s':>7} "
        f"{'prog/s':>7} {'CPU x':>6} {'wall x':>6}"
    )
    for row in rows:
        print(
            f"{row['operation']:<56} {row['cpu_seconds_per_step']:>7.3f} "
            f"{row['wall_seconds_per_step']:>7.3f} {row['programs_per_second']:>7.0f} "
            f"{row['cpu_speedup']:>6.2f} {row['wall_speedup']:>6.2f}"
        )
    if reference is not None:
        if reference.get("ran"):
            print(
                f"{'HPRL trainer step (its own code, same first batch)':<56} "
                f"{reference['cpu_seconds_per_step']:>7.3f} "
                f"{reference['wall_seconds_per_step']:>7.3f} "
                f"{args.batch / reference['wall_seconds_per_step']:>7.0f}"
            )
        else:
            print(f"HPRL trainer step: did not run:\n{reference['error']}")
    for row in reading:
        print(
            f"{row['operation']}: {row['cpu_seconds']:.2f} CPU s for {row['programs']} "
            f"programs ({row['programs_per_cpu_second']:.0f}/CPU s)"
        )
    for row in decoding:
        print(
            f"greedy masked decode, population {row['population']}: "
            f"{row['programs_per_second']:.0f} programs/s"
        )
    if args.json:
        payload = {
            "machine": platform.platform(),
            "python": sys.version.split()[0],
            "torch": torch.__version__,
            "programs": len(data),
            "mean_tokens": float(data.lengths.mean()),
            "mean_demo_states": states,
            "batch": args.batch,
            "repeats": args.repeats,
            "training": rows,
            "hprl_trainer_step": reference,
            "reading": reading,
            "decoding": decoding,
        }
        Path(args.json).write_text(json.dumps(payload, indent=2) + "\n", encoding="utf-8")
    return 0


if __name__ == "__main__":
    sys.exit(main())
