"""Training data of the VAE: programs with their demonstrations, compact in memory, and batches.

A `DemoSet` holds N programs (token ids padded with `<pad>`) and D demonstrations per program.
The reference layout (SPEC §4) stores every state one-hot (H×W×8 bools, 512 bytes); here a
demonstration keeps its walls once (they never change along it) and each state keeps only the
agent (row, col, direction) and the marker counts (67 bytes), so a few hundred thousand programs
fit in memory. `batch` turns rows into the tensors one training step needs: the token ids and
their precomputed grammar masks (SPEC §1.3; computed once for the whole set with
`karel_lang.masks.sequence_masks` and kept bit-packed) and, for the executor, the one-hot states
of every step rebuilt from the compact arrays exactly as the reference layout encodes them
(agent channel = direction, channel 4 walls, channel 5 + n for n markers, on every cell).

Sources: `DemoSet.from_reference` takes programs and demonstrations in the reference layout
(`program`, `s_h`, `a_h`, `a_h_len` of SPEC §4); `load_splits` reads the train and validation
splits of a dataset directory through `synth.dataset.loader.open_dataset` (ours, or the
published LEAPS / HPRL files).
"""

from __future__ import annotations

from collections.abc import Collection, Iterable, Sequence
from dataclasses import dataclass

import numpy as np
import torch
from tqdm import tqdm

from karel_lang.errors import KarelError, KarelValueError
from karel_lang.interpreter import WorldBatch
from karel_lang.masks import sequence_masks
from karel_lang.semantics import Semantics
from karel_lang.vocab import ID_DTYPE, Vocabulary, get_vocabulary
from karel_lang.world import AGENT_CHANNELS, COUNT_CHANNEL_OFFSET, HPRL_CHANNELS, WALL_CHANNEL
from synth.dataset.config import DatasetConfig
from synth.dataset.loader import ProgramDataset, StateSequences, open_dataset
from synth.vae.model import STOP_ACTION

__all__ = [
    "Batch",
    "DemoSet",
    "Splits",
    "demo_semantics",
    "load_split",
    "load_splits",
    "one_hot_states",
    "train_texts",
]

_IGNORE = -100  # torch's cross-entropy ignore_index


def one_hot_states(
    walls: np.ndarray, markers: np.ndarray, agent: np.ndarray, channels: int = HPRL_CHANNELS
) -> np.ndarray:
    """float32 (K, C, H, W): the reference one-hot encoding, channel-first for the CNN.

    `walls` bool (K, H, W), `markers` int (K, H, W), `agent` int (K, 3) = (row, col, dir).
    Counts above the layout's largest (C - 6) are clipped to it, as the reference's 8-channel
    layout cannot express them. The array is laid out channels-last in memory (a transposed
    view of (K, H, W, C)), the order oneDNN's CPU convolutions run fastest on.
    """
    count, height, width = walls.shape
    out = np.zeros((count, height, width, channels), dtype=np.float32)
    rows = np.arange(count)
    out[rows, agent[:, 0], agent[:, 1], agent[:, 2]] = 1.0
    out[..., WALL_CHANNEL] = walls
    counts = np.clip(markers, 0, channels - COUNT_CHANNEL_OFFSET - 1).astype(np.intp)
    out[
        rows[:, None, None],
        np.arange(height)[None, :, None],
        np.arange(width)[None, None, :],
        COUNT_CHANNEL_OFFSET + counts,
    ] = 1.0
    return out.transpose(0, 3, 1, 2)


@dataclass(frozen=True, slots=True, eq=False)
class Batch:
    """The tensors of one training step (see `ProgramVAE.forward` and `Executor.forward`)."""

    tokens: torch.Tensor
    """int64 (B, T + 1): ids from `DEF`, padded; T is the longest program in the batch."""
    lengths: torch.Tensor
    """int64 (B,): tokens per program, `DEF` included."""
    token_masks: torch.Tensor
    """bool (B, T, V): the grammar mask of each target position."""
    token_targets: torch.Tensor
    """int64 (B, T): the token after each position, `<pad>` after the last, -100 beyond."""
    demos: dict[str, torch.Tensor] | None
    """The executor's inputs (keywords of `Executor.forward`), or None."""
    action_targets: torch.Tensor | None
    """int64 (M, T'): each step's action (stop at the last state), -100 beyond."""

    def to(self, device: torch.device | str) -> Batch:
        """The same batch with every tensor on `device` (itself when already there)."""
        if torch.device(device) == self.tokens.device:
            return self

        def move(tensor: torch.Tensor) -> torch.Tensor:
            return tensor.to(device, non_blocking=True)

        return Batch(
            tokens=move(self.tokens),
            lengths=self.lengths,  # packing reads lengths on the CPU
            token_masks=move(self.token_masks),
            token_targets=move(self.token_targets),
            demos=None
            if self.demos is None
            else {
                key: value if key == "steps" else move(value) for key, value in self.demos.items()
            },
            action_targets=None if self.action_targets is None else move(self.action_targets),
        )


@dataclass(frozen=True, slots=True, eq=False)
class DemoSet:
    """N programs with D demonstrations each, in compact arrays (see the module docstring)."""

    vocab: Vocabulary
    max_len: int
    """Longest program (tokens, `DEF` included) the set may hold: the decoder's limit."""
    tokens: np.ndarray
    """int64 (N, max_len + 1): ids, padded with `<pad>` (at least one per row)."""
    lengths: np.ndarray
    """int64 (N,): tokens per program."""
    packed_masks: np.ndarray
    """uint8 (N, max_len, ceil(V / 8)): bit-packed masks of the target positions 1..max_len."""
    walls: np.ndarray
    """bool (N, D, H, W): each demonstration's walls."""
    first: np.ndarray
    """int64 (N, D): index of each demonstration's start state in the state arrays."""
    states: np.ndarray
    """int64 (N, D): states per demonstration (actions + 1)."""
    agent: np.ndarray
    """int8 (S, 3): (row, col, direction) of every state."""
    markers: np.ndarray
    """int8 (S, H, W): marker counts of every state."""
    actions: np.ndarray
    """int8 (S,): the action taken from each state; stop (5) at a demonstration's last one."""

    def __len__(self) -> int:
        return int(self.tokens.shape[0])

    @property
    def demos_per_program(self) -> int:
        return int(self.walls.shape[1])

    @property
    def shape(self) -> tuple[int, int]:
        """(H, W) of the demonstration states."""
        return int(self.walls.shape[2]), int(self.walls.shape[3])

    # -- construction -----------------------------------------------------------------------

    @classmethod
    def from_reference(
        cls,
        programs: Sequence[np.ndarray],
        s_h: Sequence[np.ndarray],
        a_h: Sequence[np.ndarray],
        a_h_len: Sequence[np.ndarray],
        *,
        vocab: Vocabulary | str = "hprl",
        max_len: int = 40,
    ) -> DemoSet:
        """Build from the reference layout, one entry per program.

        `programs[i]` int (L,) token ids (no padding; `DEF` first); `s_h[i]` bool
        (D, T, H, W, C) one-hot states; `a_h[i]` int (D, T - 1) world actions;
        `a_h_len[i]` (D,) actions per demonstration. Raises KarelValueError on ids that are
        not a valid program of at most `max_len` tokens or inconsistent demonstrations.
        """
        vocab = get_vocabulary(vocab)
        if not len(programs) == len(s_h) == len(a_h) == len(a_h_len):
            raise KarelValueError("programs, s_h, a_h and a_h_len need one entry per program")
        if not programs:
            raise KarelValueError("a DemoSet needs at least one program")
        tokens = np.full((len(programs), max_len + 1), vocab.pad_id, dtype=ID_DTYPE)
        walls, firsts, counts = [], [], []
        agent_parts, marker_parts, action_parts = [], [], []
        total = 0
        entries = zip(programs, s_h, a_h, a_h_len, strict=True)
        for i, (ids, states, actions, taken) in enumerate(entries):
            ids = np.asarray(ids, dtype=ID_DTYPE)
            if ids.ndim != 1 or ids.shape[0] > max_len:
                raise KarelValueError(
                    f"program {i} has {ids.shape[0]} tokens, more than max_len={max_len}"
                )
            tokens[i, : ids.shape[0]] = ids
            states = np.asarray(states, dtype=bool)
            taken = np.asarray(taken, dtype=np.int64)
            if states.ndim != 5 or states.shape[0] != taken.shape[0]:
                raise KarelValueError(
                    f"program {i}: s_h must be (D, T, H, W, C) with one a_h_len per demo, got "
                    f"{states.shape} and {taken.shape}"
                )
            n_states = taken + 1
            if (n_states > states.shape[1]).any() or (taken < 0).any():
                raise KarelValueError(f"program {i}: a_h_len exceeds the stored states")
            demo = np.repeat(np.arange(states.shape[0]), n_states)
            step = np.arange(demo.size) - np.repeat(np.cumsum(n_states) - n_states, n_states)
            flat = states[demo, step]  # (K, H, W, C)
            rows, cols, dirs = _agent_of(flat, i)
            agent_parts.append(np.stack([rows, cols, dirs], axis=1).astype(np.int8))
            marker_parts.append(
                np.argmax(flat[..., COUNT_CHANNEL_OFFSET:], axis=-1).astype(np.int8)
            )
            acts = np.full(demo.size, STOP_ACTION, dtype=np.int8)
            moving = step < np.repeat(taken, n_states)
            acts[moving] = np.asarray(actions)[demo[moving], step[moving]]
            action_parts.append(acts)
            walls.append(states[:, 0, :, :, WALL_CHANNEL])
            firsts.append(total + np.cumsum(n_states) - n_states)
            counts.append(n_states)
            total += demo.size
        return cls.build(
            vocab,
            max_len,
            tokens,
            np.stack(walls),
            np.stack(firsts),
            np.stack(counts),
            np.concatenate(agent_parts),
            np.concatenate(marker_parts),
            np.concatenate(action_parts),
        )

    @classmethod
    def from_sequences(
        cls, sequences: StateSequences, *, vocab: Vocabulary | str = "hprl", max_len: int = 40
    ) -> DemoSet:
        """Build from flat state sequences (`ProgramDataset.state_sequences`): what
        `from_reference` computes program by program, done for all programs at once."""
        vocab = get_vocabulary(vocab)
        count = len(sequences.tokens)
        if count == 0:
            raise KarelValueError("a DemoSet needs at least one program")
        tokens = np.full((count, max_len + 1), vocab.pad_id, dtype=ID_DTYPE)
        for i, ids in enumerate(sequences.tokens):
            if ids.shape[0] > max_len:
                raise KarelValueError(
                    f"program {i} has {ids.shape[0]} tokens, more than max_len={max_len}"
                )
            tokens[i, : ids.shape[0]] = ids
        counts = np.asarray(sequences.lengths, dtype=np.int64)  # (N, D) states per demo
        if (counts < 1).any():
            bad = int(np.flatnonzero((counts < 1).any(axis=1))[0])
            raise KarelValueError(f"program {bad}: a demonstration without states")
        if sequences.packed.shape[0] != counts.sum():
            raise KarelValueError("the states do not match the demonstrations' lengths")
        demos = counts.shape[1]
        first = (np.cumsum(counts.ravel()) - counts.ravel()).reshape(counts.shape)
        pair = np.repeat(np.arange(counts.size), counts.ravel())  # (program, demo) of a state
        step = np.arange(pair.size) - first.ravel()[pair]
        agent, markers, wall_cells = _compact_states(sequences)
        actions = np.full(pair.size, STOP_ACTION, dtype=np.int8)
        moving = step < counts.ravel()[pair] - 1
        taken = sequences.actions.reshape(counts.size, -1)
        actions[moving] = taken[pair[moving], step[moving]]
        walls = wall_cells[first.ravel()].reshape(count, demos, *sequences.shape[:2])
        return cls.build(vocab, max_len, tokens, walls, first, counts, agent, markers, actions)

    @classmethod
    def build(
        cls,
        vocab: Vocabulary | str,
        max_len: int,
        tokens: np.ndarray,
        walls: np.ndarray,
        first: np.ndarray,
        states: np.ndarray,
        agent: np.ndarray,
        markers: np.ndarray,
        actions: np.ndarray,
    ) -> DemoSet:
        """From the compact arrays themselves; computes the lengths and the packed masks.

        The masks also validate every program (KarelValueError names a bad row).
        """
        vocab = get_vocabulary(vocab)
        tokens = np.asarray(tokens, dtype=ID_DTYPE)
        if tokens.ndim != 2 or tokens.shape[1] != max_len + 1:
            raise KarelValueError(
                f"tokens must be (N, max_len + 1) = (N, {max_len + 1}), got {tokens.shape}"
            )
        masks = sequence_masks(tokens, vocab, max_len)  # (N, max_len + 1, V)
        lengths = (tokens != vocab.pad_id).sum(axis=1).astype(np.int64)
        packed = np.packbits(masks[:, 1:], axis=-1)
        return cls(
            vocab, max_len, tokens, lengths, packed,
            np.ascontiguousarray(walls, dtype=bool), np.asarray(first, dtype=np.int64),
            np.asarray(states, dtype=np.int64), np.asarray(agent, dtype=np.int8),
            np.asarray(markers, dtype=np.int8), np.asarray(actions, dtype=np.int8),
        )  # fmt: skip

    @classmethod
    def concatenate(cls, parts: Sequence[DemoSet]) -> DemoSet:
        """One set holding the programs of `parts` in order (same vocabulary and max_len)."""
        if not parts:
            raise KarelValueError("concatenate needs at least one DemoSet")
        head = parts[0]
        if any(p.vocab != head.vocab or p.max_len != head.max_len for p in parts):
            raise KarelValueError("only sets of one vocabulary and max_len can be concatenated")
        offsets = np.cumsum([0] + [p.agent.shape[0] for p in parts[:-1]])
        return cls(
            head.vocab, head.max_len,
            np.concatenate([p.tokens for p in parts]),
            np.concatenate([p.lengths for p in parts]),
            np.concatenate([p.packed_masks for p in parts]),
            np.concatenate([p.walls for p in parts]),
            np.concatenate([p.first + offset for p, offset in zip(parts, offsets, strict=True)]),
            np.concatenate([p.states for p in parts]),
            np.concatenate([p.agent for p in parts]),
            np.concatenate([p.markers for p in parts]),
            np.concatenate([p.actions for p in parts]),
        )  # fmt: skip

    def take(self, rows: np.ndarray | Sequence[int]) -> DemoSet:
        """A new set holding copies of the given programs (in that order)."""
        rows = np.asarray(rows, dtype=np.int64)
        states = self.states[rows]
        index, _, _ = _state_index(self.first[rows].ravel(), states.ravel())
        first = (np.cumsum(states.ravel()) - states.ravel()).reshape(states.shape)
        return DemoSet(
            self.vocab, self.max_len, self.tokens[rows], self.lengths[rows],
            self.packed_masks[rows], self.walls[rows], first, states, self.agent[index],
            self.markers[index], self.actions[index],
        )  # fmt: skip

    # -- batches -----------------------------------------------------------------------------

    def token_masks(self, rows: np.ndarray, steps: int) -> np.ndarray:
        """bool (B, steps, V): the grammar masks of target positions 0..steps-1 of `rows`."""
        packed = self.packed_masks[rows, :steps]
        return np.unpackbits(packed, axis=-1, count=self.vocab.size).astype(bool)

    def batch(self, rows: np.ndarray | Sequence[int], *, demos: bool = True) -> Batch:
        """The tensors of a training step over programs `rows` (with their demonstrations)."""
        rows = np.asarray(rows, dtype=np.int64)
        lengths = self.lengths[rows]
        steps = int(lengths.max())
        tokens = self.tokens[rows, : steps + 1]
        targets = tokens[:, 1:].copy()
        targets[np.arange(steps)[None, :] >= lengths[:, None]] = _IGNORE
        batch_demos = action_targets = None
        if demos:
            batch_demos, action_targets = self._demo_tensors(rows)
        return Batch(
            tokens=torch.from_numpy(tokens),
            lengths=torch.from_numpy(lengths),
            token_masks=torch.from_numpy(self.token_masks(rows, steps)),
            token_targets=torch.from_numpy(targets),
            demos=batch_demos,
            action_targets=action_targets,
        )

    def _demo_tensors(self, rows: np.ndarray) -> tuple[dict[str, torch.Tensor], torch.Tensor]:
        per = self.demos_per_program
        counts = self.states[rows].ravel()  # (M,)
        index, demo, step = _state_index(self.first[rows].ravel(), counts)
        # States in packed order (step by step, the longest demonstrations first), the order
        # the fast executor pass reads them in (`synth.vae.forcing`); `state_slot` says where
        # each goes in the (M, T) grid, so the reference pass takes any order.
        rank = np.empty(counts.size, dtype=np.int64)
        rank[np.argsort(-counts, kind="stable")] = np.arange(counts.size)
        packed = np.argsort(step * counts.size + rank[demo], kind="stable")
        index, demo, step = index[packed], demo[packed], step[packed]
        width = int(counts.max())
        walls = self.walls[rows].reshape(-1, *self.shape)
        distinct, state_index = _distinct_states(walls, demo, self.markers[index],
                                                 self.agent[index])  # fmt: skip
        shown = index[distinct]
        states = one_hot_states(walls[demo[distinct]], self.markers[shown],
                                self.agent[shown].astype(np.intp))  # fmt: skip
        taken = self.actions[index].astype(np.int64)
        previous = np.full((counts.size, width), STOP_ACTION, dtype=np.int64)
        later = step > 0
        previous[demo[later], step[later]] = self.actions[index[later] - 1]
        targets = np.full((counts.size, width), _IGNORE, dtype=np.int64)
        targets[demo, step] = taken
        tensors = {
            "demo_program": torch.from_numpy(np.repeat(np.arange(rows.size), per)),
            "states": torch.from_numpy(states),
            "state_index": torch.from_numpy(state_index),
            "state_slot": torch.from_numpy(demo * width + step),
            "previous": torch.from_numpy(previous),
            "steps": torch.from_numpy(counts.astype(np.int64)),
        }
        return tensors, torch.from_numpy(targets)

    # -- for execution reconstruction ---------------------------------------------------------

    def start_states(self, row: int) -> WorldBatch:
        """Program `row`'s demonstration start states as a batch for the interpreter."""
        first = self.first[row]
        markers = self.markers[first].astype(np.int16)
        return WorldBatch(self.walls[row], markers, self.agent[first].astype(np.int64))

    def demo_actions(self, row: int) -> list[np.ndarray]:
        """Program `row`'s demonstrated action sequences (world action indices)."""
        spans = zip(self.first[row].tolist(), self.states[row].tolist(), strict=True)
        return [self.actions[start : start + count - 1] for start, count in spans]


def _distinct_states(
    walls: np.ndarray, demo: np.ndarray, markers: np.ndarray, agent: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """For the states of a batch (each of demonstration `demo`, with `walls` per
    demonstration): the first occurrence of each distinct state, and which distinct state
    each one is (int64 (K,)). About a tenth of a batch's states repeat (a demonstration that
    returns to a state, one that does nothing), and the executor's CNN needs each only once."""
    count = demo.shape[0]
    rows = np.concatenate(
        [
            np.packbits(walls.reshape(walls.shape[0], -1), axis=1)[demo],
            markers.reshape(count, -1).astype(np.int8).view(np.uint8),
            agent.astype(np.int8).view(np.uint8),
        ],
        axis=1,
    )
    keys = np.ascontiguousarray(rows).view(np.dtype((np.void, rows.shape[1]))).ravel()
    _, first, inverse = np.unique(keys, return_index=True, return_inverse=True)
    return first, inverse.reshape(-1).astype(np.int64)


def _state_index(first: np.ndarray, counts: np.ndarray) -> tuple[np.ndarray, ...]:
    """For demonstrations starting at `first` with `counts` states: every state's index in the
    state arrays, its demonstration (0..M-1) and its step within it."""
    demo = np.repeat(np.arange(counts.size), counts)
    step = np.arange(demo.size) - np.repeat(np.cumsum(counts) - counts, counts)
    return first[demo] + step, demo, step


# The 8-channel layout packs one cell into one byte, channel 0 in the top bit: the agent's
# direction is the top nibble (one bit), the wall bit 3, the marker count's one-hot bits 2..0.
_NIBBLE_BITS = np.array([bin(v).count("1") for v in range(16)], dtype=np.int64)
_NIBBLE_DIRECTION = np.array([0, 3, 2, 0, 1, 0, 0, 0, 0] + [0] * 7, dtype=np.int64)
_COUNT_OF_BITS = np.array([0, 2, 1, 1, 0, 0, 0, 0], dtype=np.int8)  # argmax of channels 5..7


def _compact_states(sequences: StateSequences) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(agent int8 (K, 3), markers int8 (K, H, W), walls bool (K, H, W)) of packed states,
    as `_agent_of` and the count channels' argmax give them for the unpacked ones."""
    height, width, channels = sequences.shape
    if channels != HPRL_CHANNELS:  # other layouts: through the one-hot arrays
        flat = sequences.states()
        rows, cols, dirs = _agent_of(flat, -1)
        markers = np.argmax(flat[..., COUNT_CHANNEL_OFFSET:], axis=-1).astype(np.int8)
        return (
            np.stack([rows, cols, dirs], axis=1).astype(np.int8),
            markers,
            flat[..., WALL_CHANNEL],
        )
    cells = sequences.packed.reshape(-1, height * width)
    nibble = cells >> 4
    cell = np.argmax(nibble != 0, axis=1)
    found = nibble[np.arange(cell.size), cell]
    if not ((np.count_nonzero(nibble, axis=1) == 1) & (_NIBBLE_BITS[found] == 1)).all():
        raise KarelValueError("a program: a demonstration state does not hold exactly one agent")
    rows, cols = np.divmod(cell, width)
    dirs = _NIBBLE_DIRECTION[found]
    agent = np.stack([rows, cols, dirs], axis=1).astype(np.int8)
    markers = _COUNT_OF_BITS[cells & 7].reshape(-1, height, width)
    walls = ((cells >> 3) & 1).astype(bool).reshape(-1, height, width)
    return agent, markers, walls


def _agent_of(flat: np.ndarray, program: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(row, col, dir) of one-hot states (K, H, W, C) with exactly one agent channel set
    (`program` names them in the error; -1: several programs' states)."""
    agent = flat[..., :AGENT_CHANNELS]
    per_state = agent.reshape(agent.shape[0], -1)
    if not (per_state.sum(axis=1) == 1).all():
        where = f"program {program}" if program >= 0 else "a program"
        raise KarelValueError(f"{where}: a demonstration state does not hold exactly one agent")
    cell = np.argmax(per_state, axis=1)
    height, width = agent.shape[1], agent.shape[2]
    rows, rest = np.divmod(cell, width * AGENT_CHANNELS)
    cols, dirs = np.divmod(rest, AGENT_CHANNELS)
    assert (rows < height).all()
    return rows, cols, dirs


def demo_semantics(dataset: ProgramDataset) -> Semantics:
    """The rules the dataset's demonstrations were recorded under (SPEC §4: HPRL's generator
    with errors on); execution reconstruction replays decoded programs under the same rules.

    Ours: from the manifest's generation settings; the reference layouts: the defaults, which
    are the reference generator's.
    """
    settings = (dataset.manifest or {}).get("settings")
    if not settings:
        return DatasetConfig().semantics()
    fields = {k: v for k, v in settings.items() if k in DatasetConfig.__dataclass_fields__}
    # Datasets made before the branch-coverage mode existed were made without it.
    fields.setdefault("cover_branches", False)
    return DatasetConfig(**fields).semantics()


def demo_set_from_dataset(
    dataset: ProgramDataset,
    indices: np.ndarray | Sequence[int],
    *,
    max_len: int = 40,
    progress: bool = False,
    desc: str = "reading",
    chunk: int = 4096,
) -> DemoSet:
    """The programs `indices` of an opened dataset, read once into a compact `DemoSet`.

    Programs are read and compacted `chunk` at a time, so the one-hot states of the reference
    layout (about 100 kB a program) never pile up in memory.
    """
    order = np.asarray(indices).tolist()
    if not order:
        raise KarelError(f"{dataset.directory}: no programs to read ({desc})")
    parts: list[DemoSet] = []
    demos: set[int] = set()
    with tqdm(total=len(order), desc=desc, unit="prog", disable=not progress) as bar:
        for begin in range(0, len(order), chunk):
            part = order[begin : begin + chunk]
            sequences = dataset.state_sequences(part)
            if sequences is not None:  # our layout: every state at once from the chunks
                demos.update(int(n) for n in (sequences.lengths > 0).sum(axis=1))
                if len(demos) != 1:
                    raise KarelError(
                        f"{dataset.directory}: programs have {sorted(demos)} demonstrations; "
                        "the VAE batches need the same number for every program"
                    )
                parts.append(
                    DemoSet.from_sequences(sequences, vocab=dataset.vocab, max_len=max_len)
                )
                bar.update(len(part))
                continue
            examples = [dataset.example(int(i)) for i in part]
            demos.update(example.s_h.shape[0] for example in examples)
            if len(demos) != 1:
                raise KarelError(
                    f"{dataset.directory}: programs have {sorted(demos)} demonstrations; the "
                    "VAE batches need the same number for every program"
                )
            parts.append(
                DemoSet.from_reference(
                    [e.program for e in examples],
                    [e.s_h for e in examples],
                    [e.a_h for e in examples],
                    [e.a_h_len for e in examples],
                    vocab=dataset.vocab,
                    max_len=max_len,
                )
            )
            bar.update(len(examples))
    return parts[0] if len(parts) == 1 else DemoSet.concatenate(parts)


@dataclass(frozen=True, slots=True, eq=False)
class Splits:
    """The training and validation programs of a dataset, and their demonstration rules."""

    train: DemoSet
    validation: DemoSet
    semantics: Semantics
    directory: str


def load_split(
    directory: str,
    split: str = "validation",
    *,
    max_len: int = 40,
    programs: int | None = None,
    progress: bool = False,
    exclude: Collection[str] = (),
) -> tuple[DemoSet, Semantics]:
    """One split of a dataset directory in memory (its first `programs` programs if given),
    with the rules its demonstrations were recorded under.

    Programs of more than `max_len` tokens are left out (the reference loader's rule: HPRL
    keeps programs of fewer than 40 tokens), and so are the programs whose one-line text is in
    `exclude` (see `train_texts`); a vocabulary other than the model's is the caller's to check.
    """
    dataset = open_dataset(directory, token_limit=max_len + 1)
    indices = dataset.split(split)
    if exclude:
        texts = dataset.texts
        indices = indices[[texts[int(i)] not in exclude for i in indices]]
    if programs is not None:
        indices = indices[:programs]
    if indices.size == 0:
        raise KarelError(
            f"{directory}: the {split} split is empty; generate more programs with `karel dataset`"
        )
    with dataset:
        data = demo_set_from_dataset(
            dataset, indices, max_len=max_len, progress=progress, desc=f"{split} split"
        )
        return data, demo_semantics(dataset)


def train_texts(directories: Iterable[str]) -> frozenset[str]:
    """The one-line texts of every program in the train splits of `directories`: what models
    trained on those datasets have seen (`load_split(exclude=...)` leaves them out)."""
    seen: set[str] = set()
    for directory in directories:
        dataset = open_dataset(directory)
        texts = dataset.texts
        seen.update(texts[int(i)] for i in dataset.split("train"))
    return frozenset(seen)


def load_splits(
    directory: str,
    *,
    max_len: int = 40,
    train_programs: int | None = None,
    validation_programs: int | None = None,
    progress: bool = False,
) -> Splits:
    """Read a dataset directory's train and validation splits into memory (the first N
    programs of each if given; see `load_split`)."""
    train, semantics = load_split(
        directory, "train", max_len=max_len, programs=train_programs, progress=progress
    )
    validation, _ = load_split(
        directory, "validation", max_len=max_len, programs=validation_programs, progress=progress
    )
    return Splits(train, validation, semantics, str(directory))
