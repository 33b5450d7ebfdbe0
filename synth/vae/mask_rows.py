"""The grammar masks of a decoding batch as integer arrays, stepped by one compiled kernel.

`karel_lang.masks.BatchMasker` keeps each row's parser position as a stack of mask-table keys
and steps it with a dozen numpy calls per token. The decoder needs, per token, only "the
allowed token with the highest logit" and then one step, so `MaskRows` does both in one numba
call over the rows still decoding, on the same state (`keys`, `depth`, `top`, `rest`,
`budget`, with `BatchMasker`'s meaning) and the same shared `MaskTable` arrays (`rel`, `pops`,
`tail`, `tail_len`, `trans`, `expanded`). The table is filled lazily: when a row needs a key
transition that is not computed yet, the kernel stops before touching that row and says which
one; Python computes it (`MaskTable.next_keys`) and calls the kernel again from that row, so
the result is the same as if the table had been complete. Rows stepped to a key whose row is
not expanded yet are expanded (`MaskTable.ensure`) before the next mask is read.

The masks are exactly `BatchMasker`'s: a token t other than `<pad>` is allowed iff
`rel[top, t] <= budget - rest`, `<pad>` iff `rest == 0`. The choice is the first allowed token
of highest logit, as `argmax` over logits masked to -FLT_MAX gives.
`tests/synth/test_vae_decode.py` checks whole decodes against `BatchMasker`'s path.
"""

from __future__ import annotations

import numba
import numpy as np

from karel_lang.errors import KarelValueError
from karel_lang.masks import INFEASIBLE, mask_table
from karel_lang.vocab import Vocabulary

__all__ = ["MaskRows"]

# What the kernel reports in `status[0]`.
_DONE = 0
_MISSING = 1  # status[1:3] = (key, state): trans[key, state] is needed; status[3] = the row
_TOO_DEEP = 2  # a row's stack would outgrow `keys` (status[3] = the row)
_NO_TOKEN = 3  # a row has no allowed token (status[3] = the row): only complete rows may


@numba.njit(cache=True)
def _step_rows(
    logits, given, rows, start, ids, position, keys, depth, top, rest, budget,
    rel, pops, tail, tail_len, trans, expanded, chosen, live, status,
):  # fmt: skip
    """Choose (argmax under the mask, or `given[i]` when it is >= 0) and step rows[start:].

    Row i of `logits` / `given` / `chosen` / `live` is batch row `rows[i]`. Writes the token
    to `ids[row, position]` and `chosen[i]`, and whether the row is still incomplete to
    `live[i]`. Returns 1 when a stepped row's new top key is not expanded yet, else 0.
    """
    vocab = rel.shape[1]
    width = keys.shape[1]
    unexpanded = 0
    status[0] = _DONE
    for i in range(start, rows.shape[0]):
        r = rows[i]
        key = top[r]
        token = given[i]
        if token < 0:
            left = budget[r] - rest[r]
            best = np.float32(0.0)
            token = -1
            for t in range(vocab):
                if rel[key, t] <= left:
                    value = logits[i, t]
                    if token < 0 or value > best:
                        best = value
                        token = t
            if token < 0:  # a complete row (only `<pad>` is allowed): the caller's bug
                status[0] = _NO_TOKEN
                status[3] = i
                return unexpanded
        pushed = tail_len[key, token]
        d = depth[r] - pops[key, token]
        if d + pushed >= width:
            status[0] = _TOO_DEEP
            status[3] = i
            return unexpanded
        # Check every transition first, so a row is either stepped whole or left untouched.
        current = keys[r, d]
        for j in range(pushed):
            after = trans[current, tail[key, token, j]]
            if after < 0:
                status[0] = _MISSING
                status[1] = current
                status[2] = tail[key, token, j]
                status[3] = i
                return unexpanded
            current = after
        current = keys[r, d]
        for j in range(pushed):
            current = trans[current, tail[key, token, j]]
            keys[r, d + 1 + j] = current
        depth[r] = d + pushed
        top[r] = current
        rest[r] += rel[key, token] - 1
        budget[r] -= 1
        ids[r, position] = token
        chosen[i] = token
        live[i] = rest[r] != 0
        if not expanded[current]:
            unexpanded = 1
    return unexpanded


@numba.njit(cache=True)
def _fill_masks(out, top, rest, budget, rel, pad):
    """`out[r]` = row r's mask (`BatchMasker.mask`)."""
    for r in range(out.shape[0]):
        left = budget[r] - rest[r]
        for t in range(out.shape[1]):
            out[r, t] = rel[top[r], t] <= left
        out[r, pad] = rest[r] == 0


class MaskRows:
    """The masks of `batch_size` rows decoded in lockstep, all starting after `prefix`.

    Args:
        vocab: the vocabulary (its shared `MaskTable` is used and extended).
        batch_size: rows.
        max_len: longest program in tokens, the prefix included.
        prefix: token ids every row starts with (e.g. `DEF`, the decoder's first input).
    """

    def __init__(
        self, vocab: Vocabulary, batch_size: int, max_len: int, prefix: tuple[int, ...] = ()
    ) -> None:
        table = self.table = mask_table(vocab)
        self.pad = vocab.pad_id
        if max_len < table.root_rest:
            raise KarelValueError(
                f"max_len={max_len} is too short: the shortest program has {table.root_rest} tokens"
            )
        width = min(max_len, 62) + 2  # the stack grows by at most one state per token
        self.keys = np.full((batch_size, width), table.root, dtype=np.int64)
        self.depth = np.zeros(batch_size, dtype=np.int64)
        self.top = np.full(batch_size, table.root, dtype=np.int64)
        self.rest = np.full(batch_size, table.root_rest, dtype=np.int64)
        self.budget = np.full(batch_size, min(max_len, INFEASIBLE - 1), dtype=np.int64)
        self._status = np.zeros(4, dtype=np.int64)
        self._none = np.full(batch_size, -1, dtype=np.int64)  # "no given token" per row
        self._no_logits = np.zeros((batch_size, 1), dtype=np.float32)
        rows = np.arange(batch_size)
        scratch = np.zeros((batch_size, len(prefix) + 1), dtype=np.int64)
        for position, token in enumerate(prefix):
            allowed = self.masks()[:, token]
            if not allowed.all():
                raise KarelValueError(f"the prefix token {token} is not allowed at {position}")
            self.step(None, np.full(batch_size, token), rows, scratch, position)

    @property
    def complete(self) -> np.ndarray:
        """`bool[B]`: rows whose prefix is a whole program."""
        return self.rest == 0

    def masks(self) -> np.ndarray:
        """`bool[B, V]`: every row's mask."""
        out = np.empty((len(self.top), self.table.rel.shape[1]), dtype=np.bool_)
        _fill_masks(out, self.top, self.rest, self.budget, self.table.rel, self.pad)
        return out

    def step(
        self,
        logits: np.ndarray | None,
        given: np.ndarray | None,
        rows: np.ndarray,
        ids: np.ndarray,
        position: int,
    ) -> tuple[np.ndarray, np.ndarray]:
        """Step the incomplete rows `rows`, each by its best allowed token under `logits`
        (float32 (len(rows), V)) or by `given` (len(rows),) tokens; write them to
        `ids[rows, position]`. Returns (chosen tokens, still-incomplete flags), per row of
        `rows`. `given` tokens are not checked against the masks: draw them under `masks()`."""
        n = len(rows)
        chosen = np.empty(n, dtype=np.int64)
        live = np.empty(n, dtype=np.bool_)
        if given is None:
            given = self._none[:n]
        if logits is None:
            logits = self._no_logits[:n]
        table, status, start = self.table, self._status, 0
        while True:
            # The table's arrays are read anew each time: filling it in may reallocate them.
            unexpanded = _step_rows(
                logits, given, rows, start, ids, position, self.keys, self.depth, self.top,
                self.rest, self.budget, table.rel, table.pops, table.tail, table.tail_len,
                table.trans, table.expanded, chosen, live, status,
            )  # fmt: skip
            if unexpanded:
                table.ensure(self.top[rows[start:]])
            if status[0] == _DONE:
                return chosen, live
            if status[0] == _MISSING:
                start = int(status[3])
                table.next_keys(status[1:2].copy(), status[2:3].copy())
                continue
            row = int(rows[status[3]])
            if status[0] == _NO_TOKEN:
                raise KarelValueError(f"mask row {row} is complete: step only incomplete rows")
            raise RuntimeError(f"mask row {row}: a stack deeper than {self.keys.shape[1]}")
