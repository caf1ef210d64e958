"""The W3C SCXML conformance charts run themselves through the engine (``slamrt dry-run``).

Slow (about 40 s): every mandatory chart of ``../shared/data/w3c-scxml`` is started through
:func:`slamrt.engine.dryrun.dry_run` in trusted mode and must end in ``pass``, except the known
failures below (the ``*sub*.scxml`` files are children invoked by other tests, not tests).
"""

from __future__ import annotations

import contextlib
import io

import pytest

from slamrt.engine.dryrun import dry_run

# measured here: <invoke> and <send target="#_parent"> between machines, and a <data src>
# resolved against the working directory, not the chart's
KNOWN_FAILURES = {
    "test187.scxml",
    "test216.scxml",
    "test229.scxml",
    "test236.scxml",
    "test239.scxml",
    "test240.scxml",
    "test242.scxml",
    "test276.scxml",
    "test552.scxml",
    "test554.scxml",
}


@pytest.mark.slow
def test_w3c_mandatory_charts_pass_through_the_engine(shared_data):
    charts = sorted((shared_data / "w3c-scxml" / "mandatory").glob("test*.scxml"))
    charts = [c for c in charts if "sub" not in c.stem]
    if not charts:
        pytest.skip("no W3C charts in ../shared/data/w3c-scxml/mandatory")
    failed = set()
    for chart in charts:
        try:
            with contextlib.redirect_stdout(io.StringIO()):
                result = dry_run(chart, None, trusted=True)
        except Exception:  # a chart that raises counts as failed
            failed.add(chart.name)
            continue
        if "pass" not in result.final:
            failed.add(chart.name)
    assert failed <= KNOWN_FAILURES, sorted(failed - KNOWN_FAILURES)
    assert len(charts) - len(failed) >= 150
