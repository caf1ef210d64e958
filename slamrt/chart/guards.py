"""Guard expressions: a tiny language of flag names combined with ``and``, ``or``, ``not``.

A chart is untrusted input, so a guard is never evaluated as Python. This module tokenizes and
parses a guard by recursive descent into a small immutable AST (:class:`Flag`, :class:`Not`,
:class:`And`, :class:`Or`), which can be evaluated against a flag lookup, compiled to a closure,
and compared with another guard by truth table (can both hold at once?).

Limits: a guard is at most :data:`MAX_GUARD_CHARS` characters and nests ``not`` and parentheses
at most :data:`MAX_GUARD_DEPTH` deep (a :class:`GuardSyntaxError` beyond), so every recursive
walk of the AST stays far from Python's stack limit.

Grammar::

    expr   := or
    or     := and ("or" and)*
    and    := unary ("and" unary)*
    unary  := "not" unary | "(" expr ")" | NAME
"""

from __future__ import annotations

import itertools
import re
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass

import numpy as np

GUARD_SHAPE = "guard must be a boolean combination of flag names (and, or, not, parentheses)"

_TOKEN = re.compile(r"\s*(?:(?P<name>[A-Za-z_][A-Za-z0-9_]*)|(?P<op>[()])|(?P<bad>\S))")
_KEYWORDS = {"and", "or", "not"}

#: Longest guard text accepted (characters).
MAX_GUARD_CHARS = 2000
#: Deepest nesting of ``not`` and parentheses accepted in a guard.
MAX_GUARD_DEPTH = 32


class GuardSyntaxError(ValueError):
    """A guard is not a boolean combination of flag names; ``offset`` is 0-based in the text."""

    def __init__(self, message: str, offset: int) -> None:
        super().__init__(message)
        self.message = message
        self.offset = offset


@dataclass(frozen=True)
class Flag:
    """A flag name; ``offset`` is where it starts in the guard text."""

    name: str
    offset: int = 0

    def __str__(self) -> str:
        return self.name


@dataclass(frozen=True)
class Not:
    operand: Guard

    def __str__(self) -> str:
        return f"not {_wrap(self.operand)}"


@dataclass(frozen=True)
class And:
    operands: tuple[Guard, ...]

    def __str__(self) -> str:
        return " and ".join(_wrap(o) for o in self.operands)


@dataclass(frozen=True)
class Or:
    operands: tuple[Guard, ...]

    def __str__(self) -> str:
        return " or ".join(_wrap(o) for o in self.operands)


Guard = Flag | Not | And | Or


def _wrap(node: Guard) -> str:
    return str(node) if isinstance(node, Flag | Not) else f"({node})"


def _tokens(text: str) -> list[tuple[str, str, int]]:
    out: list[tuple[str, str, int]] = []
    pos = 0
    while pos < len(text):
        match = _TOKEN.match(text, pos)
        if match is None:  # only trailing whitespace is left
            break
        pos = match.end()
        kind = match.lastgroup or "bad"
        value = match.group(kind)
        start = match.start(kind)
        out.append((kind, value, start))
    return out


class _Parser:
    def __init__(self, text: str) -> None:
        self.text = text
        if len(text) > MAX_GUARD_CHARS:
            raise GuardSyntaxError(
                f"guard is {len(text)} characters long, more than the limit of {MAX_GUARD_CHARS}",
                0,
            )
        self.tokens = _tokens(text)
        self.pos = 0
        self.depth = 0

    def peek(self) -> tuple[str, str, int] | None:
        return self.tokens[self.pos] if self.pos < len(self.tokens) else None

    def fail(self, detail: str, offset: int | None = None) -> GuardSyntaxError:
        if offset is None:
            tok = self.peek()
            offset = tok[2] if tok else len(self.text)
        return GuardSyntaxError(f"{GUARD_SHAPE}; {detail}", offset)

    def parse(self) -> Guard:
        if not self.tokens:
            raise self.fail("the guard is empty", 0)
        node = self.parse_or()
        tok = self.peek()
        if tok is not None:
            raise self.fail(self._unexpected(tok), tok[2])
        return node

    def _unexpected(self, tok: tuple[str, str, int]) -> str:
        kind, value, start = tok
        if value == "(" and self.pos > 0 and self.tokens[self.pos - 1][0] == "name":
            return f"calls are not allowed: {self.tokens[self.pos - 1][1]}("
        if kind == "bad":
            return f"unexpected {value!r}"
        return f"unexpected {value!r}"

    def keyword(self, word: str) -> bool:
        tok = self.peek()
        if tok and tok[0] == "name" and tok[1] == word:
            self.pos += 1
            return True
        return False

    def _nested(self, opener: str) -> Guard:
        if opener == "not":
            return Not(self.parse_unary())
        node = self.parse_or()
        close = self.peek()
        if close is None or close[1] != ")":
            raise self.fail("missing ')'" if close is None else self._unexpected(close))
        self.pos += 1
        return node

    def parse_or(self) -> Guard:
        items = [self.parse_and()]
        while self.keyword("or"):
            items.append(self.parse_and())
        return items[0] if len(items) == 1 else Or(tuple(items))

    def parse_and(self) -> Guard:
        items = [self.parse_unary()]
        while self.keyword("and"):
            items.append(self.parse_unary())
        return items[0] if len(items) == 1 else And(tuple(items))

    def parse_unary(self) -> Guard:
        tok = self.peek()
        if tok is None:
            raise self.fail("the guard ends too early")
        kind, value, start = tok
        if (kind == "name" and value == "not") or value == "(":
            self.depth += 1
            if self.depth > MAX_GUARD_DEPTH:
                raise GuardSyntaxError(
                    f"guard nests 'not' and parentheses more than {MAX_GUARD_DEPTH} deep", start
                )
            self.pos += 1
            node = self._nested(value)
            self.depth -= 1
            return node
        if kind == "name" and value not in _KEYWORDS:
            self.pos += 1
            return Flag(value, start)
        raise self.fail(self._unexpected(tok), start)


def parse_guard(text: str) -> Guard:
    """Parse a guard; raises :class:`GuardSyntaxError` with the offset of the problem.

    >>> str(parse_guard("able_to_track and not (consistent_map or repaired)"))
    'able_to_track and not (consistent_map or repaired)'
    """
    return _Parser(text).parse()


def flag_names(node: Guard) -> list[Flag]:
    """The flags a guard reads, in text order (repeats included)."""
    if isinstance(node, Flag):
        return [node]
    if isinstance(node, Not):
        return flag_names(node.operand)
    return [f for o in node.operands for f in flag_names(o)]


def evaluate(node: Guard, values: Mapping[str, bool]) -> bool:
    """Evaluate a guard against a mapping of flag values."""
    if isinstance(node, Flag):
        return bool(values[node.name])
    if isinstance(node, Not):
        return not evaluate(node.operand, values)
    if isinstance(node, And):
        return all(evaluate(o, values) for o in node.operands)
    return any(evaluate(o, values) for o in node.operands)


def compile_guard(node: Guard, lookup: Callable[[str], bool]) -> Callable[[], bool]:
    """A closure computing the guard, calling ``lookup(flag)`` lazily (short-circuit)."""
    if isinstance(node, Flag):
        name = node.name
        return lambda: bool(lookup(name))
    if isinstance(node, Not):
        inner = compile_guard(node.operand, lookup)
        return lambda: not inner()
    parts = tuple(compile_guard(o, lookup) for o in node.operands)
    if isinstance(node, And):
        return lambda: all(p() for p in parts)
    return lambda: any(p() for p in parts)


def can_hold_together(first: Guard | None, second: Guard | None, limit: int = 16) -> bool:
    """Whether some assignment of the flags involved makes both guards true.

    ``None`` is an absent guard (always true). Beyond ``limit`` distinct flags, answers True
    (assume overlap) rather than enumerating.
    """
    names = sorted({f.name for g in (first, second) if g is not None for f in flag_names(g)})
    if len(names) > limit:
        return True
    for values in itertools.product((False, True), repeat=len(names)):
        env = dict(zip(names, values, strict=True))
        if (first is None or evaluate(first, env)) and (second is None or evaluate(second, env)):
            return True
    return False


def _table(node: Guard, columns: Mapping[str, np.ndarray]) -> np.ndarray:
    """The guard's truth value for every assignment (one column per flag, one row each)."""
    if isinstance(node, Flag):
        return columns[node.name]
    if isinstance(node, Not):
        return ~_table(node.operand, columns)
    parts = [_table(o, columns) for o in node.operands]
    out = parts[0].copy()
    for part in parts[1:]:
        if isinstance(node, And):
            out &= part
        else:
            out |= part
    return out


def first_overlaps(guards: Sequence[Guard | None], limit: int = 16) -> list[int | None]:
    """For each guard, the index of the first earlier one that can hold together with it.

    ``None`` in ``guards`` is an absent guard (always true); ``None`` in the answer: no earlier
    guard overlaps. One truth table over all the flags involved, walked once in order, so the
    cost is linear in the number of guards (times ``2**flags``). Beyond ``limit`` distinct
    flags, every guard is assumed to overlap the first one (as :func:`can_hold_together`).
    """
    names = sorted({f.name for g in guards if g is not None for f in flag_names(g)})
    if len(names) > limit:
        return [None if i == 0 else 0 for i in range(len(guards))]
    rows = np.arange(1 << len(names), dtype=np.int64)
    columns = {name: ((rows >> bit) & 1).astype(bool) for bit, name in enumerate(names)}
    everywhere = np.ones(rows.shape, dtype=bool)
    first = np.full(rows.shape, len(guards), dtype=np.int64)  # first guard true at each row
    out: list[int | None] = []
    for index, guard in enumerate(guards):
        holds = everywhere if guard is None else _table(guard, columns)
        earlier = first[holds]
        best = int(earlier.min()) if earlier.size else len(guards)
        out.append(best if best < index else None)
        first[holds & (first == len(guards))] = index
    return out
