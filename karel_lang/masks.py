"""Exact, length-aware next-token masks for grammar-constrained decoding (SPEC §1.3).

Given a prefix of token ids and a maximum program length L (tokens of the program, `<pad>` not
counted), token t is allowed iff prefix + t can still be completed to a valid program of at most
L tokens; `<pad>` (end of program) is allowed iff the prefix already is a complete program; after
a `<pad>` only `<pad>`. So greedy or sampled decoding under the mask always yields a valid program
of at most L tokens.

Everything is read off the grammar's LALR automaton (lark's parse table of `karel.lark`, start
symbol `program`), not from a hand-written checker:

* A parser *configuration* is the LR state stack. Stepping by a terminal applies the table's
  reductions for that lookahead, then its shift; an error entry on the way rejects the terminal
  (an LR parser never shifts a terminal that cannot continue the prefix).
* The fewest tokens that complete a stack come from a shortest-path search over stacks. Each
  kernel item `A -> alpha . beta` of the top state is valid for every stack that reaches the
  state (LR(0) states hold exactly the items valid for their viable prefixes), so completing it
  is an edge that costs the shortest yield of `beta`, pops `|alpha|` states and pushes
  `goto(exposed state, A)`. The target is the accepting state. Every completion has to pop the
  top state through one such item, so the search is exact.

Every distinct configuration gets an integer id. `MaskTable` keeps growable numpy tables
`next[id, token]` (the configuration after the token, -1 if the grammar rejects it) and
`need[id, token]` (the fewest tokens, this one included, of any completion that starts with it),
filled in lazily the first time a configuration is reached. Masking and stepping a batch are
then a couple of vectorised gathers: `need[ids] <= remaining` and `next[ids, tokens]`.
"""

from __future__ import annotations

import heapq
from collections.abc import Sequence
from dataclasses import dataclass
from functools import cache

import numpy as np
from lark.parsers.lalr_analysis import Reduce, Shift

from karel_lang.errors import KarelValueError
from karel_lang.grammar import _analysis_parser
from karel_lang.vocab import Vocabulary, get_vocabulary

__all__ = [
    "ENDED",
    "INFEASIBLE",
    "BatchMasker",
    "MaskState",
    "MaskTable",
    "first_token_mask",
    "mask_table",
    "sequence_masks",
]

_START = "program"
_END = "$END"
_ROOT = "$root"

INFEASIBLE = 1 << 30
"""`need` of a token the grammar rejects: larger than any length a caller can ask for."""

ENDED = 0
"""Configuration id after `<pad>`: the program has ended, only `<pad>` may follow."""

# A grammar symbol inside a rule: (name, is_terminal).
_Symbol = tuple[str, bool]
# An LR(0) item: (rule origin, rule expansion, dot position).
_Item = tuple[str, tuple[_Symbol, ...], int]
# What completing a kernel item does: (states popped, nonterminal pushed or None = accept, cost).
_Completion = tuple[int, str | None, int]
# A table entry: (True, target state) for shift/goto, (False, rule length, rule origin) to reduce.
_Action = tuple[bool, int] | tuple[bool, int, str]


@dataclass(frozen=True, slots=True)
class _Automaton:
    """The parts of the LALR automaton that stepping and completion lengths need."""

    actions: dict[int, dict[str, _Action]]
    start: int
    accept: int
    completions: dict[int, tuple[_Completion, ...]]


def _rules() -> dict[str, list[tuple[_Symbol, ...]]]:
    """The grammar's rules by origin, plus the root rule `$root -> program` of the start state."""
    by_origin: dict[str, list[tuple[_Symbol, ...]]] = {_ROOT: [((_START, False),)]}
    for rule in _analysis_parser().rules:
        expansion = tuple((sym.name, sym.is_term) for sym in rule.expansion)
        by_origin.setdefault(rule.origin.name, []).append(expansion)
    return by_origin


def _min_yields(rules: dict[str, list[tuple[_Symbol, ...]]]) -> dict[str, int]:
    """The fewest terminals each nonterminal derives (least fixed point over the rules)."""
    best = dict.fromkeys(rules, INFEASIBLE)
    changed = True
    while changed:
        changed = False
        for origin, expansions in rules.items():
            for expansion in expansions:
                cost = sum(1 if is_term else best[name] for name, is_term in expansion)
                if cost < best[origin]:
                    best[origin] = cost
                    changed = True
    return best


def _closure(kernel: frozenset[_Item], rules: dict[str, list[tuple[_Symbol, ...]]]) -> set[_Item]:
    items = set(kernel)
    todo = list(kernel)
    while todo:
        _, expansion, dot = todo.pop()
        if dot < len(expansion) and not expansion[dot][1]:
            for sub in rules[expansion[dot][0]]:
                item = (expansion[dot][0], sub, 0)
                if item not in items:
                    items.add(item)
                    todo.append(item)
    return items


@cache
def _automaton() -> _Automaton:
    """Read the LALR table and attach the LR(0) kernel items of every reachable state.

    The table holds actions only, so the item sets are rebuilt from the rules by walking the
    table's own transitions from the start state; any disagreement between the two is a bug in
    this reading and raises instead of producing wrong masks.
    """
    table = _analysis_parser().parser.parser.parser.parse_table
    rules = _rules()
    yields = _min_yields(rules)
    actions: dict[int, dict[str, _Action]] = {}
    for state, row in table.states.items():
        converted: dict[str, _Action] = {}
        for symbol, (kind, arg) in row.items():
            if kind is Shift:
                converted[symbol] = (True, arg)
            else:
                assert kind is Reduce
                converted[symbol] = (False, len(arg.expansion), arg.origin.name)
        actions[state] = converted

    start = table.start_states[_START]
    kernels: dict[int, frozenset[_Item]] = {start: frozenset({(_ROOT, rules[_ROOT][0], 0)})}
    todo = [start]
    while todo:
        state = todo.pop()
        items = _closure(kernels[state], rules)
        moves: dict[str, set[_Item]] = {}
        for origin, expansion, dot in items:
            if dot < len(expansion):
                moves.setdefault(expansion[dot][0], set()).add((origin, expansion, dot + 1))
        shifts = {sym for sym, action in actions[state].items() if action[0]}
        if shifts != set(moves):
            raise RuntimeError(f"LALR state {state}: table shifts {shifts}, items give {moves}")
        for symbol, advanced in moves.items():
            target = actions[state][symbol][1]
            kernel = frozenset(advanced)
            if target not in kernels:
                kernels[target] = kernel
                todo.append(target)
            elif kernels[target] != kernel:
                raise RuntimeError(f"LALR state {target} is reached with two different kernels")

    completions: dict[int, tuple[_Completion, ...]] = {}
    for state, kernel in kernels.items():
        best: dict[tuple[int, str | None], int] = {}
        for origin, expansion, dot in kernel:
            if dot == 0 and origin != _ROOT:
                continue  # only the start state's root item has its dot at the front
            cost = sum(1 if is_term else yields[name] for name, is_term in expansion[dot:])
            key = (dot, None if origin == _ROOT else origin)
            best[key] = min(cost, best.get(key, INFEASIBLE))
        completions[state] = tuple((pop, origin, cost) for (pop, origin), cost in best.items())
    return _Automaton(actions, start, table.end_states[_START], completions)


def _step(auto: _Automaton, stack: tuple[int, ...], terminal: str) -> tuple[int, ...] | None:
    """The stack after `terminal`, or None if the table has an error entry on the way."""
    states = list(stack)
    actions = auto.actions
    while True:
        action = actions[states[-1]].get(terminal)
        if action is None:
            return None
        if action[0]:
            states.append(action[1])
            return tuple(states)
        size, origin = action[1], action[2]  # type: ignore[misc]
        if size:
            del states[-size:]
        states.append(actions[states[-1]][origin][1])


def _is_complete(auto: _Automaton, stack: tuple[int, ...]) -> bool:
    """Whether the prefix is a whole program: end of input reduces it to the accepting state."""
    states = list(stack)
    while True:
        action = auto.actions[states[-1]].get(_END)
        if action is None or action[0]:
            return False
        size, origin = action[1], action[2]  # type: ignore[misc]
        if size:
            del states[-size:]
        states.append(auto.actions[states[-1]][origin][1])
        if states[-1] == auto.accept:
            return True


class MaskTable:
    """The configuration graph of one vocabulary, expanded lazily, as numpy tables.

    `next[c, t]` is the configuration after token t from configuration c (-1: the grammar
    rejects t there); `need[c, t]` is the fewest tokens, t itself included, of a completion of c
    that starts with t (`INFEASIBLE` if rejected; 0 for `<pad>` when c is complete). Rows are
    valid only for expanded configurations: call `ensure` on ids before reading their rows
    (`step` does so for the ids it returns). One table is shared per vocabulary (`mask_table`);
    it only grows, and it is not safe to grow from several threads at once.
    """

    def __init__(self, vocab: Vocabulary) -> None:
        self.vocab = vocab
        self._auto = _automaton()
        columns: dict[str, list[int]] = {}
        for index, terminal in enumerate(vocab.terminal_of):
            if terminal is not None:
                columns.setdefault(terminal, []).append(index)
        self._columns = tuple((name, np.array(ids)) for name, ids in columns.items())
        self._stacks: list[tuple[int, ...]] = []
        self._ids: dict[tuple[int, ...], int] = {}
        self._min_rest: list[int] = []
        capacity = 256
        self.next = np.full((capacity, vocab.size), -1, dtype=np.int64)
        self.need = np.full((capacity, vocab.size), INFEASIBLE, dtype=np.int64)
        self.expanded = np.zeros(capacity, dtype=bool)
        ended = self._intern(())
        assert ended == ENDED
        self.next[ENDED, vocab.pad_id] = ENDED
        self.need[ENDED, vocab.pad_id] = 0
        self.expanded[ENDED] = True
        self.initial = self._intern((self._auto.start,))
        """Configuration id of the empty prefix."""

    def __len__(self) -> int:
        """Number of configurations seen so far."""
        return len(self._stacks)

    @property
    def expanded_count(self) -> int:
        """Number of configurations whose rows have been filled in."""
        return int(self.expanded[: len(self._stacks)].sum())

    def min_rest(self, config: int) -> int:
        """The fewest tokens that complete configuration `config` (0 if it is complete)."""
        return self._min_rest[config]

    def _intern(self, stack: tuple[int, ...]) -> int:
        config = self._ids.get(stack)
        if config is not None:
            return config
        config = len(self._stacks)
        if config == len(self.expanded):
            self._grow()
        self._min_rest.append(self._min_completion(stack) if stack else 0)
        self._stacks.append(stack)
        self._ids[stack] = config
        return config

    def _grow(self) -> None:
        capacity = 2 * len(self.expanded)
        size = self.vocab.size
        old = len(self.expanded)
        next_ = np.full((capacity, size), -1, dtype=np.int64)
        need = np.full((capacity, size), INFEASIBLE, dtype=np.int64)
        expanded = np.zeros(capacity, dtype=bool)
        next_[:old], need[:old], expanded[:old] = self.next, self.need, self.expanded
        self.next, self.need, self.expanded = next_, need, expanded

    def _min_completion(self, stack: tuple[int, ...]) -> int:
        """Dijkstra over stacks; known configurations end the search with their stored value."""
        auto = self._auto
        accept: tuple[int, ...] = ()
        frontier: list[tuple[int, tuple[int, ...]]] = [(0, stack)]
        settled: set[tuple[int, ...]] = set()
        while frontier:
            cost, current = heapq.heappop(frontier)
            if current == accept:
                return cost
            if current in settled:
                continue
            settled.add(current)
            known = self._ids.get(current)  # the source itself is not interned yet
            if known is not None:
                heapq.heappush(frontier, (cost + self._min_rest[known], accept))
                continue
            for pop, origin, extra in auto.completions[current[-1]]:
                if origin is None:
                    heapq.heappush(frontier, (cost + extra, accept))
                    continue
                base = current[: len(current) - pop]
                goto = auto.actions[base[-1]][origin][1]
                heapq.heappush(frontier, (cost + extra, (*base, goto)))
        raise RuntimeError(f"no completion of LR stack {stack}; the grammar has a useless symbol")

    def _expand(self, config: int) -> None:
        stack = self._stacks[config]
        for terminal, columns in self._columns:
            after = _step(self._auto, stack, terminal)
            if after is None:
                continue
            target = self._intern(after)  # may grow the tables: index them only afterwards
            self.next[config, columns] = target
            self.need[config, columns] = 1 + self._min_rest[target]
        if _is_complete(self._auto, stack):
            self.next[config, self.vocab.pad_id] = ENDED
            self.need[config, self.vocab.pad_id] = 0
        self.expanded[config] = True

    def ensure(self, configs: np.ndarray) -> None:
        """Fill in the rows of any configuration in `configs` (ids >= 0) not expanded yet."""
        fresh = ~self.expanded[configs]
        if fresh.any():
            for config in np.unique(configs[fresh]).tolist():
                self._expand(config)

    def step(self, configs: np.ndarray, tokens: np.ndarray) -> np.ndarray:
        """The configurations after `tokens` (one per row); -1 where the grammar rejects it.

        Length limits are not checked here; see `masks` and `BatchMasker`.
        """
        configs = np.asarray(configs, dtype=np.int64)
        self.ensure(configs)
        after = self.next[configs, tokens]
        valid = after >= 0
        self.ensure(after[valid])
        return after

    def masks(self, configs: np.ndarray, remaining: np.ndarray | int) -> np.ndarray:
        """`bool[B, V]`: the tokens allowed from each configuration with `remaining` tokens left.

        `remaining` (per row or one number) is the maximum program length minus the tokens
        already in the prefix.
        """
        configs = np.asarray(configs, dtype=np.int64)
        self.ensure(configs)
        left = np.minimum(np.asarray(remaining, dtype=np.int64), INFEASIBLE - 1)
        return self.need[configs] <= left[..., None]

    def describe(self, config: int) -> str:
        """A short text of the configuration for messages (the LR stack)."""
        if config == ENDED:
            return "after <pad>"
        return f"LR stack {list(self._stacks[config])}"


def mask_table(vocab: Vocabulary | str) -> MaskTable:
    """The shared, lazily growing `MaskTable` of a vocabulary (one per vocabulary)."""
    return _table_for(get_vocabulary(vocab))


@cache
def _table_for(vocab: Vocabulary) -> MaskTable:
    return MaskTable(vocab)


def _token_id(vocab: Vocabulary, token: int | str) -> int:
    if isinstance(token, str):
        return vocab.id_of(token)
    return _check_id(vocab, token)


def _check_id(vocab: Vocabulary, token: int | np.integer) -> int:
    if isinstance(token, (bool, np.bool_)) or not isinstance(token, (int, np.integer)):
        raise KarelValueError(f"a token id must be an integer, got {token!r}")
    vocab.token_of(int(token))  # raises VocabularyError when out of range
    return int(token)


def _check_max_len(max_len: int) -> int:
    if isinstance(max_len, (bool, np.bool_)) or not isinstance(max_len, (int, np.integer)):
        raise KarelValueError(f"max_len must be an integer token count, got {max_len!r}")
    return int(max_len)


def _check_ids_array(vocab: Vocabulary, ids: np.ndarray, what: str) -> None:
    if ids.size and not np.issubdtype(ids.dtype, np.integer):
        raise KarelValueError(f"{what} must be integer token ids, got dtype {ids.dtype}")
    if ids.size and (ids.min() < 0 or ids.max() > vocab.pad_id):
        bad = ids[(ids < 0) | (ids > vocab.pad_id)].reshape(-1)[0]
        raise KarelValueError(
            f"{what} holds id {int(bad)}, outside the {vocab.name} vocabulary (0..{vocab.pad_id})"
        )


def _allowed_text(vocab: Vocabulary, mask: np.ndarray) -> str:
    words = [vocab.tokens[i] for i in np.flatnonzero(mask)]
    return ", ".join(words) if words else "nothing (the prefix cannot be completed in time)"


class MaskState:
    """The incremental mask of one sequence: step by token ids, ask for the mask at any time.

    `max_len` is given per `mask` call, so one state serves any length budget; `step` checks
    the grammar only. Cheap to copy (`copy`), e.g. for beam search.
    """

    __slots__ = ("_table", "config", "ids", "vocab")

    def __init__(self, vocab: Vocabulary | str, prefix: Sequence[int | str] = ()) -> None:
        self.vocab = get_vocabulary(vocab)
        self._table = mask_table(self.vocab)
        self.config = self._table.initial
        """The current configuration id in the shared `MaskTable`."""
        self.ids: list[int] = []
        """The token ids stepped so far."""
        for token in prefix:
            self.step(token)

    @property
    def length(self) -> int:
        """Tokens of the program so far (`<pad>` not counted)."""
        pad = self.vocab.pad_id
        return sum(1 for i in self.ids if i != pad)

    @property
    def is_complete(self) -> bool:
        """Whether the prefix is a whole program (or has ended): `<pad>` is allowed."""
        return self._table.min_rest(self.config) == 0

    @property
    def is_ended(self) -> bool:
        """Whether a `<pad>` has been stepped: from now on only `<pad>` is allowed."""
        return self.config == ENDED

    @property
    def min_remaining(self) -> int:
        """The fewest further tokens of any completion (0 when complete)."""
        return self._table.min_rest(self.config)

    def step(self, token: int | str) -> MaskState:
        """Append one token (id or text); KarelValueError if the grammar rejects it here."""
        index = _token_id(self.vocab, token)
        after = int(self._table.step(np.array([self.config]), np.array([index]))[0])
        if after < 0:
            prefix = " ".join(self.vocab.tokens[i] for i in self.ids) or "(empty)"
            allowed = _allowed_text(self.vocab, self._table.masks([self.config], INFEASIBLE)[0])
            raise KarelValueError(
                f"token {self.vocab.tokens[index]!r} (id {index}) cannot follow {prefix!r}; "
                f"allowed there: {allowed}"
            )
        self.config = after
        self.ids.append(index)
        return self

    def mask(self, max_len: int) -> np.ndarray:
        """`bool[V]`: tokens t such that prefix + t completes to a program of <= max_len tokens."""
        left = _check_max_len(max_len) - self.length
        return self._table.masks(np.array([self.config]), left)[0]

    def copy(self) -> MaskState:
        """An independent state at the same position."""
        other = MaskState.__new__(MaskState)
        other.vocab, other._table, other.config = self.vocab, self._table, self.config
        other.ids = list(self.ids)
        return other


class BatchMasker:
    """Masks for a batch of sequences decoded in lockstep under one length budget.

    Typical use, with the decoder's first input being `DEF` (SPEC §1.2)::

        masker = BatchMasker.for_decoding("hprl", batch_size, max_len=40)
        for _ in range(40 - 1):
            logits[~masker.mask()] = -inf
            tokens = sample(logits)
            masker.step(tokens)

    `max_len` counts every token of the program, the given prefix (e.g. `DEF`) included and
    `<pad>` excluded. `step` refuses tokens that the current mask does not allow, so the
    sequences are always valid prefixes that can still finish within `max_len`.
    """

    __slots__ = ("_remaining", "_table", "configs", "lengths", "max_len", "vocab")

    def __init__(
        self,
        vocab: Vocabulary | str,
        batch_size: int,
        max_len: int,
        prefix: Sequence[int | str] = (),
    ) -> None:
        self.vocab = get_vocabulary(vocab)
        self._table = mask_table(self.vocab)
        self.max_len = _check_max_len(max_len)
        shortest = self._table.min_rest(self._table.initial)
        if self.max_len < shortest:
            raise KarelValueError(
                f"max_len={self.max_len} is too short: the shortest program has {shortest} tokens"
            )
        if batch_size < 0:
            raise KarelValueError(f"batch_size must be >= 0, got {batch_size}")
        self.configs = np.full(batch_size, self._table.initial, dtype=np.int64)
        """Configuration id of each row in the shared `MaskTable`."""
        self.lengths = np.zeros(batch_size, dtype=np.int64)
        """Program tokens stepped so far in each row (`<pad>` not counted)."""
        self._remaining = np.full(batch_size, min(self.max_len, INFEASIBLE - 1), dtype=np.int64)
        self._table.ensure(self.configs)
        for token in prefix:
            self.step(np.full(batch_size, _token_id(self.vocab, token), dtype=np.int64))

    @classmethod
    def for_decoding(cls, vocab: Vocabulary | str, batch_size: int, max_len: int) -> BatchMasker:
        """A masker that has already consumed `DEF`, the decoder's first input (SPEC §1.2)."""
        return cls(vocab, batch_size, max_len, prefix=("DEF",))

    @property
    def batch_size(self) -> int:
        return len(self.configs)

    @property
    def remaining(self) -> np.ndarray:
        """Tokens each row may still add before reaching `max_len`."""
        return self._remaining.copy()

    @property
    def complete(self) -> np.ndarray:
        """`bool[B]`: rows whose prefix is a whole program (or has ended)."""
        return self._table.need[self.configs, self.vocab.pad_id] == 0

    @property
    def ended(self) -> np.ndarray:
        """`bool[B]`: rows that have stepped `<pad>`."""
        return self.configs == ENDED

    def mask(self) -> np.ndarray:
        """`bool[B, V]`: the tokens each row may take next (every row allows at least one)."""
        return self._table.need[self.configs] <= self._remaining[:, None]

    def step(self, tokens: np.ndarray | Sequence[int]) -> None:
        """Advance every row by its token; KarelValueError if a token is not allowed."""
        tokens = np.asarray(tokens)
        if tokens.shape != self.configs.shape:
            raise KarelValueError(
                f"step() takes one token per row: expected shape {self.configs.shape}, "
                f"got {tokens.shape}"
            )
        table = self._table
        need = _gather(table.need, self.configs, tokens, self.vocab)
        ok = need <= self._remaining
        if not ok.all():
            row = int(np.flatnonzero(~ok)[0])
            token = int(tokens[row])
            allowed = _allowed_text(self.vocab, self.mask()[row])
            raise KarelValueError(
                f"row {row}: token {self.vocab.tokens[token]!r} (id {token}) is not allowed "
                f"after {int(self.lengths[row])} tokens with max_len={self.max_len}; allowed "
                f"there: {allowed}. Mask the logits with mask() before choosing tokens"
            )
        self.configs = table.next[self.configs, tokens]
        counted = tokens != self.vocab.pad_id
        self.lengths += counted
        self._remaining -= counted
        table.ensure(self.configs)


def _gather(
    values: np.ndarray, configs: np.ndarray, tokens: np.ndarray, vocab: Vocabulary
) -> np.ndarray:
    """`values[configs, tokens]`, with token ids checked first (ids and dtype)."""
    if tokens.size:
        if not np.issubdtype(tokens.dtype, np.integer):
            raise KarelValueError(f"token ids must be integers, got dtype {tokens.dtype}")
        low, high = int(tokens.min()), int(tokens.max())
        if low < 0 or high > vocab.pad_id:
            bad = low if low < 0 else high
            raise KarelValueError(
                f"token id {bad} is outside the {vocab.name} vocabulary (0..{vocab.pad_id})"
            )
    return values[configs, tokens]


def first_token_mask(
    vocab: Vocabulary | str, max_len: int, prefix: Sequence[int | str] = ("DEF",)
) -> np.ndarray:
    """`bool[V]`: the mask of the first generated token after `prefix` (default: `DEF`)."""
    state = MaskState(vocab, prefix)
    return state.mask(max_len)


def sequence_masks(ids: np.ndarray, vocab: Vocabulary | str, max_len: int) -> np.ndarray:
    """The masks of whole (teacher-forced) sequences: `bool[B, T, V]` for `ids` of `[B, T]`.

    The mask at position t allows the tokens that may follow `ids[:, :t]` (position 0: the empty
    prefix, so only `DEF`). Every true token must be allowed by its own mask: a sequence that is
    invalid, longer than `max_len`, or has a non-pad token after a pad raises KarelValueError
    naming the row and position. A 1-D `ids` gives `[T, V]`.
    """
    vocab = get_vocabulary(vocab)
    limit = _check_max_len(max_len)
    array = np.asarray(ids)
    if array.ndim not in (1, 2):
        raise KarelValueError(f"ids must be [B, T] (or [T]), got shape {array.shape}")
    single = array.ndim == 1
    batch = array[None, :] if single else array
    _check_ids_array(vocab, batch, "ids")
    batch = batch.astype(np.int64, copy=False)
    table = mask_table(vocab)
    rows, steps = batch.shape
    out = np.empty((rows, steps, vocab.size), dtype=bool)
    configs = np.full(rows, table.initial, dtype=np.int64)
    remaining = np.full(rows, min(limit, INFEASIBLE - 1), dtype=np.int64)
    table.ensure(configs)
    need, next_ = table.need, table.next
    pad = vocab.pad_id
    for t in range(steps):
        tokens = batch[:, t]
        out[:, t] = need[configs] <= remaining[:, None]
        ok = need[configs, tokens] <= remaining
        if not ok.all():
            row = int(np.flatnonzero(~ok)[0])
            prefix = " ".join(vocab.tokens[i] for i in batch[row, :t]) or "(empty)"
            token = vocab.tokens[int(tokens[row])]
            raise KarelValueError(
                f"ids row {row}, position {t}: {token!r} cannot follow {prefix!r} in a program "
                f"of at most {limit} tokens; allowed there: {_allowed_text(vocab, out[row, t])}"
            )
        configs = next_[configs, tokens]
        remaining -= tokens != pad
        table.ensure(configs)
        need, next_ = table.need, table.next  # ensure() may have grown the tables
    return out[0] if single else out
