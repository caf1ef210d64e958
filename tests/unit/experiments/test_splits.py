"""The log cuts of ``slamrt experiment splits``: two sessions and a kidnapping, and the table."""

from __future__ import annotations

import pytest

from slamrt.errors import DataError
from slamrt.experiments.splits import SplitRow, markdown, run_splits, write_kidnap, write_split


def _log(scans: int) -> list[str]:
    """A CARMEN log: a PARAM line, then per scan one ODOM line and the FLASER line, and after
    it the ODOM line that re-anchors on it (as the corrected logs have)."""
    lines = ["PARAM robot_front_laser_max 50\n"]
    for k in range(scans):
        lines.append(f"ODOM {k}.0 0 0 0 0 0 {k}.1 h {k}.1\n")
        lines.append(f"FLASER 2 1.0 1.0 {k}.0 0 0 {k}.0 0 0 {k}.2 h {k}.2\n")
        lines.append(f"ODOM {k}.0 0 0 0 0 0 {k}.3 h {k}.3\n")
    return lines


def _scans(path) -> list[str]:
    return [line.split()[4] for line in path.read_text().splitlines() if line.startswith("FLASER")]


def test_a_split_keeps_its_scans_and_the_param_lines(tmp_path) -> None:
    lines = _log(10)
    out = write_split(lines, tmp_path / "s2.log", 4, 10**9)
    text = out.read_text()
    assert text.startswith("PARAM")
    assert _scans(out) == [f"{k}.0" for k in range(4, 10)]


def test_a_kidnapping_drops_the_scans_and_the_motion_across_the_gap(tmp_path) -> None:
    out = write_kidnap(_log(10), tmp_path / "k.log", 3, 6)
    assert _scans(out) == [f"{k}.0" for k in (0, 1, 2, 6, 7, 8, 9)]
    odom = [line.split()[7] for line in out.read_text().splitlines() if line.startswith("ODOM")]
    # after scan 2 only its re-anchoring line; no ODOM line of the gap or before scan 6
    assert "2.3" in odom and not {"3.1", "4.1", "5.1", "6.1"} & set(odom)


def test_a_cut_outside_the_log_is_refused_before_any_run(tmp_path) -> None:
    log = tmp_path / "tiny.log"
    log.write_text("".join(_log(20)))
    relations = tmp_path / "r.relations"
    relations.write_text("")
    with pytest.raises(DataError, match="outside"):
        run_splits(log, relations, tmp_path / "out", splits=[5], kidnaps=[10], gap=60)
    assert not (tmp_path / "out").exists()


def test_the_table_counts_maps_and_ratios() -> None:
    rows = [
        SplitRow("split", 100, 1, 0.07, 0.07, 1.0, 12),
        SplitRow("kidnap", 400, 1, 0.7, 0.07, 10.0, None, None),
    ]
    text = markdown(rows)
    assert "| kidnap | 400 | 1 | 0.7000 | 0.0700 | 10.00 | never | - |" in text
    assert "2 of 2 runs end as one map; ratio <= 1.2 in 1 of 2 (worst 10.00)." in text
