"""Every corrected CARMEN log in ``../shared/data``, run whole with the default configuration.

Each log runs once through the real-log benchmark (``slamrt experiment logs``: its own child
process, scored against the log's GMapping poses, evaluation only), and the row is checked two
ways:

* ``test_regression_guard``: what holds today, with a margin, so that a change that makes a
  log worse fails. The bounds come from the worst of five runs of the code of ``MEASURED_ON``
  (docs/results.md, "Real CARMEN logs"): SuperLU and CHOLMOD on OpenBLAS's default kernel, and
  SuperLU on its SkylakeX, Sandybridge and Prescott kernels (``OPENBLAS_CORETYPE``). They
  differ in the last digits of the scan matching and the graph solution, and on some logs that
  is not rounding: a near-tie of the 2D tracker in a fast turn (belgioioso, scans 307-313:
  0.39 m with the default kernel, 0.98 m with SkylakeX) or a wrong relocalization that the
  sensor test catches on some runs only moves the APE by up to 0.6 m. Against that worst
  run: at least its share of posed scans minus 5 points, at most its maps plus 2 (or plus a
  quarter, whichever is more), an APE rmse at most 1.5 x its APE plus 0.05 m.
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

#: The code the bounds were measured on (``git rev-parse --short HEAD``, plus uncommitted work).
MEASURED_ON = "04a44d7 (the Localized fit gate and the relocalizer's held pools), 2026-12-25"

# The issue's targets (issue "Every real log, not just Intel"), the same for every log.
TARGET_MAPS = 1
TARGET_POSED_PCT = 95.0
TARGET_APE_M = 0.3


@dataclass(frozen=True)
class Measured:
    """A log and what its default run gave on ``MEASURED_ON``."""

    path: str  # under ../shared/data
    posed_pct: float  # SuperLU, the default kernel
    maps: int
    ape_rmse: float
    worst: tuple[float, int, float]  # (posed %, maps, APE rmse): the worst of the five runs
    slow: bool = False  # over about a minute of CPU time

    @property
    def meets_targets(self) -> bool:
        return (
            self.maps <= TARGET_MAPS
            and self.posed_pct >= TARGET_POSED_PCT
            and self.ape_rmse <= TARGET_APE_M
        )


R = "radish-gfs-corrected/"

# path; posed %, maps, APE rmse (m) with SuperLU on the default kernel; the worst of the five
# runs; the CPU seconds of the run in the comment
LOGS: dict[str, Measured] = {
    "intel": Measured("intel/intel-corrected.log.gz", 99.3, 1, 0.167, (99.2, 1, 0.255)),  # 10 s
    # 28 s; 0.106-0.124 m on all five runs since a Localized fit that jumps with less of the
    # scan on the known map waits for the next fit (0.25-0.33 m before, on four runs)
    "fr079": Measured(
        "fr079/freiburg-079-corrected.log.gz", 99.9, 1, 0.108, (99.9, 1, 0.124), slow=True
    ),
    # 15 s (largest of 2 maps on all five runs). The worst APE is SkylakeX's: its merge is right
    # edge by edge (within 0.08 m and 1.4 degrees), but it joins the start area, which is 4 m
    # off inside its own map (tracker heading errors in spins of 40-50 degrees a scan), and
    # which on the other runs stays a map of its own, unscored
    "mit-csail": Measured("mit-csail/csail-corrected.log.gz", 94.8, 2, 0.716, (94.8, 2, 5.269)),
    "aces": Measured("aces/aces-corrected.log.gz", 98.9, 1, 0.109, (98.9, 1, 0.158)),  # 8 s
    "acapulco": Measured(R + "acapulco-corrected.log.gz", 98.8, 1, 0.183, (98.8, 1, 0.748)),
    # 8 s (one map; every relocalization within 0.08 m of the reference's relative pose)
    "belgioioso": Measured(R + "belgioioso-corrected.log.gz", 97.7, 1, 0.395, (97.7, 1, 0.983)),
    "edmonton": Measured(R + "edmonton-corrected.log.gz", 99.4, 1, 0.468, (99.1, 1, 0.468)),
    "fhw": Measured(R + "fhw-corrected.log.gz", 98.8, 1, 0.156, (98.0, 1, 0.190)),  # 8 s
    "freiburg-101": Measured(R + "freiburg-101-corrected.log.gz", 98.3, 1, 0.072, (98.3, 1, 0.074)),
    # 85 s, 467 MB peak; the APE is the largest of the 37 maps'
    "freiburg-campus": Measured(
        R + "freiburg-campus-corrected.log.gz", 91.9, 37, 3.030, (91.8, 38, 3.030), slow=True
    ),
    "infinite-corridor": Measured(
        R + "infinite-corridor-corrected.log.gz", 99.7, 1, 0.559, (99.6, 1, 0.604)
    ),  # 18 s
    "orebro": Measured(R + "orebro-corrected.log.gz", 97.0, 2, 1.368, (96.6, 2, 1.414)),  # 2 maps
    "seattle": Measured(R + "seattle-corrected.log.gz", 99.2, 1, 0.042, (99.2, 1, 0.057)),  # 4 s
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
    posed, maps, ape = measured.worst
    assert row["posed_pct"] >= posed - 5.0, row
    assert row["maps"] <= maps + max(2, maps // 4), row
    assert row["ape_rmse"] is not None and row["ape_rmse"] <= 1.5 * ape + 0.05, row


@pytest.mark.parametrize("name", _params(target=True))
def test_issue_target(
    name: str, shared_data: Path, tmp_path_factory: pytest.TempPathFactory
) -> None:
    row = _row(name, shared_data, tmp_path_factory)
    assert row["exit_code"] == 0 and row["final"]
    assert row["maps"] == TARGET_MAPS, row["scored"]
    assert row["posed_pct"] >= TARGET_POSED_PCT
    assert row["ape_rmse"] is not None and row["ape_rmse"] <= TARGET_APE_M
