"""The guard language: flags with and/or/not and parentheses; everything else is refused."""

from __future__ import annotations

import itertools

import pytest

from slamrt.chart.guards import (
    GUARD_SHAPE,
    GuardSyntaxError,
    can_hold_together,
    compile_guard,
    evaluate,
    flag_names,
    parse_guard,
)


@pytest.mark.parametrize(
    "text",
    ["a", "not a", "a and b", "a or b and c", "not (a or b)", "((a))", "a and not b or c"],
)
def test_valid_guards_round_trip(text):
    node = parse_guard(text)
    assert str(parse_guard(str(node))) == str(node)
    names = sorted({f.name for f in flag_names(node)})
    for values in itertools.product((False, True), repeat=len(names)):
        env = dict(zip(names, values, strict=True))
        assert evaluate(parse_guard(str(node)), env) == evaluate(node, env)


def test_precedence_is_not_then_and_then_or():
    node = parse_guard("a or b and not c")
    for a, b, c in itertools.product((False, True), repeat=3):
        assert evaluate(node, {"a": a, "b": b, "c": c}) == (a or (b and not c))


@pytest.mark.parametrize(
    ("text", "detail", "offset"),
    [
        ("__import__('os').system('x')", "calls are not allowed: __import__(", 10),
        ("self.flags", "unexpected '.'", 4),
        ("a == True", "unexpected '='", 2),
        ("a + 1", "unexpected '+'", 2),
        ("1", "unexpected '1'", 0),
        ("'a'", 'unexpected "\'"', 0),
        ("a and", "ends too early", 5),
        ("(a", "missing ')'", 2),
        ("a b", "unexpected 'b'", 2),
        ("", "empty", 0),
        ("lambda: a", "unexpected ':'", 6),
        ("[a for a in b]", "unexpected '['", 0),
        ("a if b else c", "unexpected 'if'", 2),
        ("not", "ends too early", 3),
        ("a and or b", "unexpected 'or'", 6),
    ],
)
def test_anything_but_flag_logic_is_refused(text, detail, offset):
    with pytest.raises(GuardSyntaxError) as info:
        parse_guard(text)
    assert info.value.message.startswith(GUARD_SHAPE)
    assert detail in info.value.message
    assert info.value.offset == offset


def test_flag_names_keep_offsets_in_text_order():
    flags = flag_names(parse_guard("alpha and not (beta or alpha)"))
    assert [(f.name, f.offset) for f in flags] == [("alpha", 0), ("beta", 15), ("alpha", 23)]


def test_compiled_guard_short_circuits_and_never_evals():
    asked = []

    def lookup(name):
        asked.append(name)
        return name == "a"

    check = compile_guard(parse_guard("a or b"), lookup)
    assert check() is True
    assert asked == ["a"]
    assert compile_guard(parse_guard("not a and b"), lookup)() is False


@pytest.mark.parametrize(
    ("first", "second", "together"),
    [
        ("a", "not a", False),
        ("a and b", "a", True),
        ("a and not b", "b or not a", False),
        ("a", "b", True),
        (None, "a", True),
        ("able_to_track and consistent_map", "not consistent_map", False),
    ],
)
def test_can_hold_together_by_truth_table(first, second, together):
    g1 = parse_guard(first) if first else None
    g2 = parse_guard(second) if second else None
    assert can_hold_together(g1, g2) is together
