"""The W3C SCXML conformance suite (mandatory tests, Python datamodel) through OUR loader.

Each test is read by slamrt's lxml front end in trusted mode, built on python-statemachine
and run until it terminates (invoked children and delayed sends included); it must end in a
configuration containing ``pass``. The working directory is elsewhere: relative ``src``
references must resolve against the chart's folder. Bare python-statemachine 3.2.2 passes 155
of 160; the five it fails are listed with the reason and marked ``xfail(strict=True)`` so that
a fix shows.
"""

from __future__ import annotations

import pytest

from slamrt.chart import check_chart, load_chart
from tests.paths import PROJECT_ROOT

MANDATORY = (PROJECT_ROOT / ".." / "shared" / "data" / "w3c-scxml" / "mandatory").resolve()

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


@pytest.mark.parametrize("path", _cases())
def test_w3c_mandatory(path, shared_data, tmp_path, monkeypatch):
    if path is None:
        pytest.skip("W3C suite not found under ../shared/data/w3c-scxml")
    monkeypatch.chdir(tmp_path)  # not the chart's folder: <data src>, <invoke src> are relative
    errors = [d for d in check_chart(path, trusted=True) if d.severity == "error"]
    assert errors == []
    machine = load_chart(path, trusted=True).build(guard=lambda _: False, call=lambda _: None)
    machine.wait(5.0)  # invoked children run in threads and send to the parent's queue
    assert "pass" in machine.configuration, sorted(machine.configuration)


PARENT = """<scxml xmlns="http://www.w3.org/2005/07/scxml" datamodel="python" initial="s0">
  <datamodel><data id="x" src="file:value.txt"/><data id="child" expr="'file:' + 'b.scxml'"/>
  </datamodel>
  <state id="s0">
    <invoke src="file:a.scxml"/>
    <transition event="done.invoke" cond="x == 42" target="s1"/>
    <transition event="*" target="fail"/>
  </state>
  <state id="s1">
    <invoke srcexpr="child"/>
    <transition event="done.invoke" target="pass"/>
    <transition event="*" target="fail"/>
  </state>
  <final id="pass"/><final id="fail"/>
</scxml>
"""
CHILD = """<scxml xmlns="http://www.w3.org/2005/07/scxml" datamodel="python"><final id="f"/></scxml>
"""


def test_relative_src_resolves_against_the_chart_folder(tmp_path, monkeypatch):
    folder = tmp_path / "charts"
    folder.mkdir()
    (folder / "parent.scxml").write_text(PARENT)
    (folder / "value.txt").write_text("42")
    (folder / "a.scxml").write_text(CHILD)
    (folder / "b.scxml").write_text(CHILD)
    elsewhere = tmp_path / "elsewhere"
    elsewhere.mkdir()
    monkeypatch.chdir(elsewhere)
    chart = load_chart("../charts/parent.scxml", trusted=True)
    assert chart.base_dir == str(folder.resolve())
    machine = chart.build(guard=lambda _: False, call=lambda _: None)
    assert machine.wait(5.0)
    assert machine.configuration == {"pass"}


def test_w3c_suite_is_complete(shared_data):
    if not MANDATORY.is_dir():
        pytest.skip("W3C suite not found under ../shared/data/w3c-scxml")
    cases = [p for p in MANDATORY.glob("*.scxml") if "sub" not in p.stem]
    assert len(cases) == 160
    assert set(KNOWN_FAILURES) <= {p.stem for p in cases}
