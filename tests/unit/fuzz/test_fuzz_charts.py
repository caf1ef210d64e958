"""Fuzzing of charts: mutated charts either load (and dry-run) or give a SlamrtError naming them.

Seeds are the shipped ``statecharts/slam.scxml`` and the charts of ``tests/charts/valid``. The
generators flip bytes, truncate, nest states and guards deeply, blow attributes up, put random
delays on ``<send>``, and try DOCTYPE, entity, XInclude and encoding tricks. Each case is loaded
in-process with the default bindings; a chart that loads is also dry-run for a few steps with the
fake components. Every outcome must be a loaded chart or a :class:`~slamrt.errors.SlamrtError`
(at load: a :class:`~slamrt.errors.ChartError` naming the file); any other exception fails.

Work per case is bounded by the chart limits (file size, states, transitions, guard length and
depth, delays), not by timing; a per-case alarm of :data:`CASE_GUARD_S` seconds only turns a hang
into a failure instead of a stuck suite. The default suite runs a few examples per generator
(seconds in all); ``-m slow`` runs many.
"""

from __future__ import annotations

import signal
import tempfile
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from pathlib import Path

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from slamrt.chart import default_bindings, load_chart
from slamrt.chart.limits import MAX_STATE_DEPTH
from slamrt.engine.dryrun import dry_run
from slamrt.engine.script import script_from_steps
from slamrt.errors import ChartError, SlamrtError

ROOT = Path(__file__).resolve().parents[3]
SEEDS = [
    ROOT / "statecharts" / "slam.scxml",
    *sorted((ROOT / "tests/charts/valid").glob("*.scxml")),
]
SEED_BYTES = [p.read_bytes() for p in SEEDS]

#: Seconds one case may take before it counts as a hang (generous: cases take milliseconds).
CASE_GUARD_S = 120
SMALL = 3  # examples per generator in the default suite
LARGE = 300  # examples per generator with -m slow

SCRIPT = script_from_steps(
    [{}, {"flags": {"initialized": True, "able_to_track": True}}, {}, {"events": ["interrupt"]}]
)


@contextmanager
def _guard(seconds: int) -> Iterator[None]:
    def hang(signum, frame):  # pragma: no cover - only on a hang
        raise AssertionError(f"fuzz case did not finish within {seconds} s")

    previous = signal.signal(signal.SIGALRM, hang)
    signal.alarm(seconds)
    try:
        yield
    finally:
        signal.alarm(0)
        signal.signal(signal.SIGALRM, previous)


def check_case(data: bytes) -> str:
    """Write ``data`` as a chart, load and maybe dry-run it; the outcome's name."""
    with tempfile.TemporaryDirectory() as folder, _guard(CASE_GUARD_S):
        path = Path(folder) / "fuzz.scxml"
        path.write_bytes(data)
        try:
            load_chart(path, bindings=default_bindings())
        except ChartError as exc:
            assert exc.path == str(path), f"error does not name the chart: {exc!r}"
            assert str(path) in str(exc)
            return "refused"
        try:
            dry_run(path, SCRIPT, wait_s=0.5)
        except SlamrtError:
            return "run error"
        return "ran"


def _seed() -> st.SearchStrategy[bytes]:
    return st.sampled_from(SEED_BYTES)


@st.composite
def byte_flips(draw) -> bytes:
    data = bytearray(draw(_seed()))
    for _ in range(draw(st.integers(1, 8))):
        index = draw(st.integers(0, len(data) - 1))
        data[index] = draw(st.integers(0, 255))
    return bytes(data)


@st.composite
def truncations(draw) -> bytes:
    data = draw(_seed())
    return data[: draw(st.integers(0, len(data)))]


def _insert_after_root(data: bytes, fragment: bytes) -> bytes:
    """``fragment`` just inside the ``<scxml ...>`` start tag."""
    start = data.find(b"<scxml")
    end = data.find(b">", start)
    return data[: end + 1] + fragment + data[end + 1 :]


def _wrap_top(data: bytes, opening: bytes, closing: bytes) -> bytes:
    """The root's children wrapped in ``opening``...``closing``."""
    start = data.find(b"<scxml")
    end = data.find(b">", start)
    close = data.rfind(b"</scxml>")
    return data[: end + 1] + opening + data[end + 1 : close] + closing + data[close:]


@st.composite
def deep_nesting(draw) -> bytes:
    data = draw(_seed())
    depth = draw(st.integers(1, 4 * MAX_STATE_DEPTH))
    kind = draw(st.sampled_from(["state", "parallel", "guard-not", "guard-paren", "history"]))
    if kind in ("state", "parallel"):
        opening = b"".join(b'<%s id="N%d">' % (kind.encode(), i) for i in range(depth))
        return _wrap_top(data, opening, b"</%s>" % kind.encode() * depth)
    if kind == "history":
        fragment = b'<state id="HA"><history id="HH" type="deep"><transition target="HH"/>'
        fragment += b'</history><state id="HB"/></state>'
        return _insert_after_root(data, fragment)
    word = b"not " if kind == "guard-not" else b"("
    guard = word * depth + b"initialized" + (b")" * depth if kind == "guard-paren" else b"")
    fragment = b'<state id="G"><transition cond="' + guard + b'" target="G"/></state>'
    return _insert_after_root(data, fragment)


@st.composite
def huge_attributes(draw) -> bytes:
    data = draw(_seed())
    size = draw(st.integers(1, 200_000))
    kind = draw(st.sampled_from(["id", "cond", "event", "op", "unknown", "target"]))
    filler = b"a" * size
    if kind == "cond" and b'cond="' in data:  # an existing guard made huge
        value = b" and ".join([b"initialized"] * max(1, size // 16))
        return data.replace(b'cond="', b'cond="' + value + b" and ", 1)
    if kind == "cond":
        value = b" and ".join([b"initialized"] * max(1, size // 16))
        fragment = b'<state id="H"><transition cond="' + value + b'"/></state>'
    elif kind == "op":
        fragment = b'<state id="H"><onentry><slam:call op="' + filler + b'"/></onentry></state>'
    elif kind == "unknown":
        fragment = b'<state id="H" zz="' + filler + b'"/>'
    elif kind == "target":
        fragment = b'<state id="H"><transition event="e" target="' + filler + b'"/></state>'
    else:
        fragment = b'<state %s="%s"/>' % (kind.encode(), filler)
    return _insert_after_root(data, fragment)


_DELAYS = st.one_of(
    st.integers(0, 4_000_000).map(lambda n: f"{n}ms"),
    st.floats(0, 4000, allow_nan=False).map(lambda x: f"{x:.3f}s"),
    st.from_regex(r"\A-?[0-9]{0,30}(\.[0-9]{0,6})?(ms|s|m|h|)\Z", fullmatch=True),
    st.sampled_from(["nan s", "infs", "1e400ms", "0s", "0ms", ".5s", "3600s", "3600.001s", " 1s "]),
    st.text(max_size=40),
)


@st.composite
def random_delays(draw) -> bytes:
    data = draw(_seed())
    delay = draw(_DELAYS).replace("&", "&amp;").replace("<", "&lt;").replace('"', "&quot;")
    send = ('<send event="woke" delay="' + delay + '"/>').encode("utf-8", errors="replace")
    at = data.find(b"<onentry>")
    if at < 0:  # a state of its own (unreachable, hence refused: still a case)
        return _insert_after_root(data, b'<state id="D"><onentry>' + send + b"</onentry></state>")
    at += len(b"<onentry>")
    return data[:at] + send + data[at:]


_TRICKS = [
    b'<!DOCTYPE scxml [<!ENTITY a "aaaaaaaaaa"><!ENTITY b "&a;&a;&a;&a;">]>',
    b'<!DOCTYPE scxml SYSTEM "file:///etc/passwd">',
    b'<!DOCTYPE scxml [<!ENTITY x SYSTEM "http://127.0.0.1:9/x">]>',
    b"<!DOCTYPE scxml>",
    b'<?xml-stylesheet href="x.xsl"?>',
]


@st.composite
def entity_tricks(draw) -> bytes:
    data = draw(_seed())
    trick = draw(st.sampled_from(["doctype", "entity-ref", "xinclude", "cdata", "encoding"]))
    if trick == "doctype":
        declaration = data.find(b"?>") + 2 if data.startswith(b"<?xml") else 0
        data = data[:declaration] + draw(st.sampled_from(_TRICKS)) + data[declaration:]
    elif trick == "entity-ref":
        data = _insert_after_root(data, b'<state id="E"><transition event="&a;&#0;"/></state>')
    elif trick == "xinclude":
        data = _insert_after_root(
            data, b'<xi:include xmlns:xi="http://www.w3.org/2001/XInclude" href="/etc/passwd"/>'
        )
    elif trick == "cdata":
        data = _insert_after_root(data, b"<![CDATA[<state id='C'/>]]>")
    if trick == "encoding" or draw(st.booleans()):
        text = data.decode("utf-8", errors="replace")
        codec = draw(st.sampled_from(["utf-16", "utf-16-le", "utf-32", "utf-32-be", "latin-1"]))
        if codec == "latin-1":
            text = text.replace('encoding="UTF-8"', 'encoding="ISO-8859-1"')
        data = text.encode(codec, errors="replace")
    return data


GENERATORS: dict[str, Callable[[], st.SearchStrategy[bytes]]] = {
    "byte_flips": byte_flips,
    "truncations": truncations,
    "deep_nesting": deep_nesting,
    "huge_attributes": huge_attributes,
    "random_delays": random_delays,
    "entity_tricks": entity_tricks,
}

_COMMON = {
    "deadline": None,
    "derandomize": True,
    "database": None,
    "suppress_health_check": [HealthCheck.too_slow, HealthCheck.data_too_large],
}


@pytest.mark.parametrize("name", sorted(GENERATORS))
def test_fuzz_charts(name: str) -> None:
    @settings(max_examples=SMALL, **_COMMON)  # type: ignore[arg-type]
    @given(GENERATORS[name]())
    def run(data: bytes) -> None:
        check_case(data)

    run()


@pytest.mark.slow
@pytest.mark.parametrize("name", sorted(GENERATORS))
def test_fuzz_charts_slow(name: str) -> None:
    @settings(max_examples=LARGE, **{**_COMMON, "derandomize": False})  # type: ignore[arg-type]
    @given(GENERATORS[name]())
    def run(data: bytes) -> None:
        check_case(data)

    run()


def test_seeds_load_and_run() -> None:
    """The unmutated seeds are valid charts that dry-run (the generators start from sound input)."""
    assert [check_case(data) for data in SEED_BYTES] == ["ran"] * len(SEED_BYTES)
