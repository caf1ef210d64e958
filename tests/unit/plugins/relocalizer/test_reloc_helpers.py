"""Helpers of the relocalization tests: a kidnapped or split copy of a CARMEN log (cut as
``slamrt experiment splits`` cuts it), the config. Kept out of the components: only the tests
and the experiments cut logs and read the reference.
"""

from __future__ import annotations

import json
from pathlib import Path

from slamrt.experiments.splits import read_log_lines, write_kidnap, write_split
from slamrt.io.relations import Relations

RELOC_CONFIG = """
chart = "slam"
[components.tracker]
plugin = "kiss_icp"
[components.map_merger]
plugin = "local_maps"
[components.loop_detector]
plugin = "fake"
[components.loop_validator]
plugin = "consensus"
[components.global_optimizer]
plugin = "posegraph"
[components.relocalizer]
plugin = "{relocalizer}"
[components.map_repair]
plugin = "pool_removal"
[components.map_store]
plugin = "folder"
checkpoint_every = 0
"""


def config_text(relocalizer: str = "global2d") -> str:
    """The test config: real tracker, merger, validator, optimizer; no loop detector."""
    return RELOC_CONFIG.format(relocalizer=relocalizer)


def kidnapped_log(source: Path, target: Path, start: int, stop: int) -> Path:
    """A copy of ``source`` without scans ``start`` to ``stop - 1`` and with no odometry motion
    across the gap (the robot was carried): everything after the ODOM line that re-anchors on
    scan ``start - 1`` up to scan ``stop`` is left out, so the increment is the identity."""
    return write_kidnap(read_log_lines(source), target, start, stop)


def split_log(source: Path, target: Path, start: int, stop: int) -> Path:
    """A copy of ``source`` with scans ``start`` to ``stop - 1`` only (one session)."""
    return write_split(read_log_lines(source), target, start, stop)


def entered_sequence(trace: Path) -> list[tuple[int, list[str]]]:
    """(step, states entered) of every step of a trace file that entered a state."""
    out = []
    for line in trace.read_text(encoding="utf-8").splitlines():
        record = json.loads(line)
        if record.get("entered"):
            out.append((record["step"], record["entered"]))
    return out


def scan_times(source: Path) -> list[float]:
    """The log time of every FLASER scan of ``source``, in file order (what the cut counts)."""
    times = []
    for line in read_log_lines(source):
        if line.startswith("FLASER "):
            fields = line.split()
            times.append(float(fields[int(fields[1]) + 8]))
    return times


def relations_outside(relations: Relations, offset: float, start: float, stop: float) -> Relations:
    """The relations with neither end in the log-time stretch [start, stop): the ones that a run
    with those scans removed can be scored on like the uncut run."""
    t1, t2 = relations.t1 - offset, relations.t2 - offset
    keep = ~(((t1 >= start) & (t1 < stop)) | ((t2 >= start) & (t2 < stop)))
    return Relations(
        relations.t1[keep], relations.t2[keep], relations.deltas[keep], relations.lines[keep]
    )
