"""The W3C SCXML conformance suite (mandatory tests, Python datamodel) through OUR loader.

Each test is read by slamrt's lxml front end in trusted mode, built on python-statemachine
and run until it terminates (invoked children and delayed sends included); it must end in a
configuration containing ``pass``. Bare python-statemachine 3.2.2 passes 155 of 160; the five
it fails are listed with the reason and marked ``xfail(strict=True)`` so that a fix shows.
"""

from __future__ import annotations

import time
from pathlib import Path

import pytest

from slamrt.chart import check_chart, load_chart

MANDATORY = (
    Path(__file__).resolve().parents[1] / ".." / "shared" / "data" / "w3c-scxml" / "mandatory"
).resolve()

KNOWN_FAILURES = {
    "test187": "python-statemachine delivers a delayed <send> of an invoked child after the "
    "child session has terminated (SCXML 6.2.4 says it must be cancelled)",
    "test229": "autoforward of the parent's external events into an invoked child is not "
    "implemented by python-statemachine 3.2.2",
    "test236": "an event the invoked child sends from its final state's <onexit> arrives after "
    "done.invoke instead of before it",
    "test240": "<invoke namelist> values do not override the invoked child's own <data> values "
    "(only <param> does)",
    "test554": "an error while evaluating <invoke>'s namelist does not cancel the invocation, "
    "so done.invoke still arrives",
}


def _cases() -> list:
    if not MANDATORY.is_dir():
        return [pytest.param(None, id="no-shared-data")]
    params = []
    for path in sorted(MANDATORY.glob("*.scxml")):
        if "sub" in path.stem:
            continue  # documents invoked by other tests
        reason = KNOWN_FAILURES.get(path.stem)
        marks = [pytest.mark.xfail(strict=True, reason=reason)] if reason else []
        params.append(pytest.param(path, id=path.stem, marks=marks))
    return params


def _run_to_completion(machine, timeout_s: float = 5.0) -> None:
    """Invoked children and delayed sends run on other threads: poll until done."""
    sm = machine.machine
    deadline = time.monotonic() + timeout_s
    while not sm.is_terminated and time.monotonic() < deadline:
        time.sleep(0.02)
        sm._engine.processing_loop()


@pytest.mark.parametrize("path", _cases())
def test_w3c_mandatory(path, shared_data, monkeypatch, capsys):
    if path is None:
        pytest.skip("W3C suite not found under ../shared/data/w3c-scxml")
    monkeypatch.chdir(path.parent)  # <data src> and <invoke src> are relative to the test
    errors = [d for d in check_chart(path, trusted=True) if d.severity == "error"]
    assert errors == []
    machine = load_chart(path, trusted=True).build(guard=lambda _: False, call=lambda _: None)
    _run_to_completion(machine)
    assert "pass" in machine.configuration, sorted(machine.configuration)


def test_w3c_suite_is_complete(shared_data):
    if not MANDATORY.is_dir():
        pytest.skip("W3C suite not found under ../shared/data/w3c-scxml")
    cases = [p for p in MANDATORY.glob("*.scxml") if "sub" not in p.stem]
    assert len(cases) == 160
    assert set(KNOWN_FAILURES) <= {p.stem for p in cases}
