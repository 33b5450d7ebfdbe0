"""Benchmark of the grammar masks: masked random decoding and teacher-forced mask arrays.

    .venv/bin/python benchmarks/masks.py [--vocab hprl] [--batch 256] [--steps 40] [--json PATH]

Decoding starts from `DEF` (the decoder's first input) with max_len = --steps, and runs --steps
mask+step rounds over the batch, sampling a uniformly random allowed token in each row
(Gumbel-style argmax of random scores under the mask). Rows:

* cold: the first batch ever, which reads the LALR table and fills mask keys in lazily;
* warm (same seed): the same batch again, every configuration cached; the target is <= 10 ms;
* warm (new seeds): fresh seeds after --warmup batches, which may still meet a few new keys;
* the mask+step columns exclude the sampling, which a model would do on its own logits.

`sequence_masks` is timed on the decoded batch (`[batch, steps+1]` ids, DEF included).
Single-threaded numpy; times are wall-clock medians over --repeats runs.
"""

from __future__ import annotations

import argparse
import json
import platform
import statistics
import sys
import time
from pathlib import Path

import numpy as np

from karel_lang.masks import BatchMasker, mask_table, sequence_masks
from karel_lang.vocab import get_vocabulary


def decode(vocab: str, batch: int, steps: int, seed: int) -> tuple[float, float, np.ndarray]:
    """One masked random decoding; returns (total seconds, mask+step seconds, ids)."""
    rng = np.random.default_rng(seed)
    scores = rng.random((steps, batch, get_vocabulary(vocab).size))
    inner = 0.0
    start = time.perf_counter()
    masker = BatchMasker.for_decoding(vocab, batch, max_len=steps)
    columns = [np.zeros(batch, dtype=np.int64)]  # DEF (id 0) in every row
    for t in range(steps):
        tick = time.perf_counter()
        mask = masker.mask()
        inner += time.perf_counter() - tick
        tokens = np.argmax(scores[t] * mask, axis=1)
        tick = time.perf_counter()
        masker.step(tokens)
        inner += time.perf_counter() - tick
        columns.append(tokens)
    total = time.perf_counter() - start
    return total, inner, np.stack(columns, axis=1)


def run(vocab: str, batch: int, steps: int, repeats: int, warmup: int) -> dict[str, object]:
    table = mask_table(vocab)
    rows: list[dict[str, object]] = []

    def record(name: str, totals: list[float], inners: list[float], configs: int) -> None:
        rows.append(
            {
                "case": name,
                "total_ms": 1e3 * statistics.median(totals),
                "mask_step_ms": 1e3 * statistics.median(inners),
                "min_total_ms": 1e3 * min(totals),
                "new_keys": configs,
            }
        )

    before = len(table)
    total, inner, ids = decode(vocab, batch, steps, seed=0)
    record("cold (first batch)", [total], [inner], len(table) - before)

    results = [decode(vocab, batch, steps, seed=0) for _ in range(repeats)]
    record("warm (same seed)", [r[0] for r in results], [r[1] for r in results], 0)

    for seed in range(1, 1 + warmup):  # warm-up on other seeds: the key set saturates
        decode(vocab, batch, steps, seed)
    before = len(table)
    results = [decode(vocab, batch, steps, seed=10**6 + i) for i in range(repeats)]
    record(
        "warm (new seeds)",
        [r[0] for r in results],
        [r[1] for r in results],
        len(table) - before,
    )

    times = []
    for _ in range(repeats):
        tick = time.perf_counter()
        masks = sequence_masks(ids, vocab, max_len=steps)
        times.append(time.perf_counter() - tick)
    seconds = statistics.median(times)
    sequences = {
        "shape": list(masks.shape),
        "ms_per_batch": 1e3 * seconds,
        "sequences_per_s": ids.shape[0] / seconds,
        "tokens_per_s": ids.size / seconds,
    }
    lengths = (ids != get_vocabulary(vocab).pad_id).sum(axis=1)
    return {
        "vocab": vocab,
        "batch": batch,
        "steps": steps,
        "repeats": repeats,
        "warmup_batches": warmup,
        "decoding": rows,
        "sequence_masks": sequences,
        "mean_program_tokens": float(lengths.mean()),
        "keys": len(table),
        "expanded_keys": table.expanded_count,
        "python": sys.version.split()[0],
        "numpy": np.__version__,
        "machine": platform.machine(),
    }


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--vocab", choices=("hprl", "leaps"), default="hprl")
    parser.add_argument("--batch", type=int, default=256)
    parser.add_argument("--steps", type=int, default=40)
    parser.add_argument("--repeats", type=int, default=20)
    parser.add_argument(
        "--warmup", type=int, default=100, help="batches decoded before the new-seed row"
    )
    parser.add_argument("--json", type=Path, default=None, metavar="PATH")
    args = parser.parse_args(argv)
    result = run(args.vocab, args.batch, args.steps, args.repeats, args.warmup)

    print(f"masked random decoding, {args.vocab}: {args.batch} sequences x {args.steps} steps")
    print(f"{'case':<22}{'total ms':>10}{'mask+step ms':>14}{'min total ms':>14}{'new keys':>10}")
    for row in result["decoding"]:  # type: ignore[union-attr]
        print(
            f"{row['case']:<22}{row['total_ms']:>10.2f}{row['mask_step_ms']:>14.2f}"
            f"{row['min_total_ms']:>14.2f}{row['new_keys']:>10}"
        )
    seq = result["sequence_masks"]
    print(
        f"sequence_masks {tuple(seq['shape'])}: {seq['ms_per_batch']:.2f} ms per batch, "  # type: ignore[index]
        f"{seq['sequences_per_s']:,.0f} sequences/s"  # type: ignore[index]
    )
    print(
        f"mean program length {result['mean_program_tokens']:.1f} tokens; "
        f"{result['keys']} mask keys seen, {result['expanded_keys']} expanded"
    )
    if args.json:
        args.json.write_text(json.dumps(result, indent=2) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
