"""The W3C SCXML conformance charts run themselves through ``slamrt dry-run --trusted --json``.

Each mandatory chart of ``../shared/data/w3c-scxml/mandatory`` (the ``*sub*.scxml`` files are
children invoked by other tests, not tests) goes through the CLI, from a working directory that
is NOT the chart's folder (relative ``src`` must resolve against the chart), and must print a
JSON object whose ``final`` holds ``pass``. The five python-statemachine gaps of
:mod:`tests.test_w3c` are the only failures, as strict xfails: the engine path and the loader
path pass the same 155 of 160.

The whole suite through the CLI takes about 40 s (16 charts sleep for their delayed sends, 28 s
between them), so it is ``slow``; the default suite runs a sample of 21 quick charts: the five
whose ``<invoke src>``, ``<invoke srcexpr>`` or ``<data src>`` is relative, other invoked
children, datamodel, ``<foreach>``, ``<script>``, ``_event``, errors, parallel and history.
"""

from __future__ import annotations

import json

import pytest

from slamrt.cli import main
from tests.unit.chart.test_w3c import KNOWN_FAILURES, MANDATORY

SAMPLE = (
    *("test216", "test239", "test242", "test276", "test552"),  # relative src / srcexpr
    *("test215", "test220", "test226", "test245", "test247", "test530"),  # invoke
    *("test144", "test150", "test153", "test159", "test176", "test194", "test199"),
    *("test488", "test504", "test580"),
)


def _cases(sample: tuple[str, ...] | None = None) -> list:
    if not MANDATORY.is_dir():
        return [pytest.param(None, id="no-shared-data")]
    params = []
    for path in sorted(MANDATORY.glob("test*.scxml")):
        if "sub" in path.stem or (sample is not None and path.stem not in sample):
            continue
        reason = KNOWN_FAILURES.get(path.stem)
        marks = [pytest.mark.xfail(strict=True, reason=reason)] if reason else []
        params.append(pytest.param(path, id=path.stem, marks=marks))
    return params


def _dry_run_json(path, capsys) -> dict:
    try:
        main(["dry-run", str(path), "--trusted", "--json"])
    except SystemExit as exc:
        assert exc.code in (0, None), capsys.readouterr().err
    return json.loads(capsys.readouterr().out)  # stdout holds the JSON object only


def _check(path, tmp_path, monkeypatch, capsys) -> None:
    if path is None:
        pytest.skip("W3C suite not found under ../shared/data/w3c-scxml")
    monkeypatch.chdir(tmp_path)
    result = _dry_run_json(path, capsys)
    assert result["steps"] == []
    assert "pass" in result["final"], result["final"]


@pytest.mark.slow
@pytest.mark.parametrize("path", _cases())
def test_w3c_chart_passes_through_the_dry_run_cli(path, shared_data, tmp_path, monkeypatch, capsys):
    _check(path, tmp_path, monkeypatch, capsys)


@pytest.mark.parametrize("path", _cases(SAMPLE))
def test_w3c_sample_passes_through_the_dry_run_cli(
    path, shared_data, tmp_path, monkeypatch, capsys
):
    _check(path, tmp_path, monkeypatch, capsys)


def test_the_cli_run_covers_the_whole_suite(shared_data):
    if not MANDATORY.is_dir():
        pytest.skip("W3C suite not found under ../shared/data/w3c-scxml")
    cases = [c for c in _cases() if c.values[0] is not None]
    assert len(cases) == 160
    assert sum(1 for c in cases if not c.marks) == 155
    assert len(_cases(SAMPLE)) == len(SAMPLE) == 21
