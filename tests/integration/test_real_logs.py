"""Every corrected CARMEN log in ``../shared/data``, run whole with the default configuration.

Each log runs once through the real-log benchmark (``slamrt experiment logs``: its own child
process, scored against the log's GMapping poses, evaluation only), and the row is checked two
ways:

* ``test_regression_guard``: what holds today, with a margin, so that a change that makes a
  log worse fails. The bounds are the figures measured on the code of the date in
  ``MEASURED_ON`` (docs/results.md, "Real CARMEN logs"): at least the share of posed scans
  measured minus 5 points, at most the maps measured plus 2 (or plus a quarter, whichever is more),
  an APE rmse at most 1.5 x the measured one plus 0.05 m. Why these margins hold on other
  machines: the four OpenBLAS kernels (``OPENBLAS_CORETYPE``) and SuperLU/CHOLMOD change the
  last digits of the scan matching and the graph solution, which on these logs moves a
  borderline loss or closure by a frame or two and the APE by a few centimetres; a whole extra
  map or a drift of half the error again is a change of behaviour, not of rounding.
* ``test_issue_target``: the issue's targets (one map at the end, a pose for at least 95% of
  the scans, APE rmse at most 0.3 m). Where a log misses them on ``MEASURED_ON`` the test is
  ``xfail``: it reports the gap, and an XPASS in the summary says the log met them on this
  machine. Not strict: a log near the target crosses it with the solver or the kernel
  (belgioioso's APE is 0.395 m with SuperLU and 0.224 m with CHOLMOD on the same tree), and
  the guard above is what fails when a log gets worse.

Runs over about a minute of CPU time are marked ``slow``.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

import pytest

from slamrt.experiments.logs import run_logs

# (the optimizer's gtsam-like LM schedule, 6b48746, moved the APE of single runs both ways:
# intel 0.128 -> 0.167, acapulco 0.152 -> 0.183, infinite-corridor 0.480 -> 0.559, campus
# 1.865 -> 2.835 m; mit-csail 1.142 -> 0.737, belgioioso 1.099 -> 0.395, fr079 0.131 -> 0.110)
#: The code the bounds were measured on (``git rev-parse --short HEAD``, plus uncommitted work).
MEASURED_ON = "dace0f1, 2026-12-25"

# The issue's targets (issue "Every real log, not just Intel"), the same for every log.
TARGET_MAPS = 1
TARGET_POSED_PCT = 95.0
TARGET_APE_M = 0.3


@dataclass(frozen=True)
class Measured:
    """A log and what its default run gave on ``MEASURED_ON``."""

    path: str  # under ../shared/data
    posed_pct: float
    maps: int
    ape_rmse: float
    slow: bool = False  # over about a minute of CPU time

    @property
    def meets_targets(self) -> bool:
        return (
            self.maps <= TARGET_MAPS
            and self.posed_pct >= TARGET_POSED_PCT
            and self.ape_rmse <= TARGET_APE_M
        )


R = "radish-gfs-corrected/"

# path, posed %, maps, APE rmse (m) as measured; the CPU seconds of the run in the comment
LOGS: dict[str, Measured] = {
    "intel": Measured("intel/intel-corrected.log.gz", 99.3, 1, 0.167),  # 10 s
    "fr079": Measured("fr079/freiburg-079-corrected.log.gz", 99.7, 1, 0.110, slow=True),  # 47 s
    # 12 s (largest of 3 maps; every merge within 0.35 m of the reference's relative pose, the
    # APE from a tracker error inside the merged map)
    "mit-csail": Measured("mit-csail/csail-corrected.log.gz", 95.8, 3, 0.737),
    "aces": Measured("aces/aces-corrected.log.gz", 98.9, 1, 0.109),  # 7 s
    "acapulco": Measured(R + "acapulco-corrected.log.gz", 98.8, 1, 0.183),  # 14 s
    # 7 s (one map; every relocalization within 0.07 m of the reference's relative pose)
    "belgioioso": Measured(R + "belgioioso-corrected.log.gz", 97.7, 1, 0.395),
    "edmonton": Measured(R + "edmonton-corrected.log.gz", 99.4, 1, 0.468),  # 4 s
    "fhw": Measured(R + "fhw-corrected.log.gz", 94.3, 7, 0.171),  # 9 s (largest of 7 maps)
    "freiburg-101": Measured(R + "freiburg-101-corrected.log.gz", 98.3, 1, 0.072),  # 4 s
    # 48 s, 529 MB peak; the APE is the largest of the 43 maps'
    "freiburg-campus": Measured(R + "freiburg-campus-corrected.log.gz", 90.6, 43, 2.835, slow=True),
    "infinite-corridor": Measured(R + "infinite-corridor-corrected.log.gz", 99.7, 1, 0.559),  # 14 s
    "orebro": Measured(R + "orebro-corrected.log.gz", 97.0, 2, 1.368),  # 16 s (largest of 2 maps)
    "seattle": Measured(R + "seattle-corrected.log.gz", 99.2, 1, 0.042),  # 3 s
}

_ROWS: dict[str, dict[str, Any]] = {}


def _row(name: str, shared_data: Path, tmp_path_factory: pytest.TempPathFactory) -> dict:
    """The benchmark row of log ``name``, run once for both tests; skips if the log is absent."""
    log = shared_data / LOGS[name].path
    if not log.is_file():
        pytest.skip(f"{log} not found")
    if name not in _ROWS:
        out = tmp_path_factory.mktemp(f"real-{name}")
        (_ROWS[name],) = run_logs([log], out)["logs"]
    return _ROWS[name]


def _params(target: bool) -> list[Any]:
    params = []
    for name, measured in LOGS.items():
        marks = [pytest.mark.slow] if measured.slow else []
        if target and not measured.meets_targets:
            marks.append(
                pytest.mark.xfail(
                    strict=False,
                    reason=f"{name} misses the issue's targets today: {measured.maps} maps, "
                    f"{measured.posed_pct:.0f}% posed, APE {measured.ape_rmse:.2f} m",
                )
            )
        params.append(pytest.param(name, marks=marks, id=name))
    return params


@pytest.mark.parametrize("name", _params(target=False))
def test_regression_guard(
    name: str, shared_data: Path, tmp_path_factory: pytest.TempPathFactory
) -> None:
    measured = LOGS[name]
    row = _row(name, shared_data, tmp_path_factory)
    assert row["exit_code"] == 0 and not row["error"], row.get("error")
    assert row["final"], "the chart did not reach Final"
    assert row["posed_pct"] >= measured.posed_pct - 5.0, row
    assert row["maps"] <= measured.maps + max(2, measured.maps // 4), row
    assert row["ape_rmse"] is not None and row["ape_rmse"] <= 1.5 * measured.ape_rmse + 0.05, row


@pytest.mark.parametrize("name", _params(target=True))
def test_issue_target(
    name: str, shared_data: Path, tmp_path_factory: pytest.TempPathFactory
) -> None:
    row = _row(name, shared_data, tmp_path_factory)
    assert row["exit_code"] == 0 and row["final"]
    assert row["maps"] == TARGET_MAPS, row["scored"]
    assert row["posed_pct"] >= TARGET_POSED_PCT
    assert row["ape_rmse"] is not None and row["ape_rmse"] <= TARGET_APE_M
