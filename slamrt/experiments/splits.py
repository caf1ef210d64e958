"""Intel in two sessions split at many scans, and kidnapped at many scans: maps and accuracy.

:func:`run_splits` runs the default configuration on

* the uncut log (the reference run);
* for each split scan ``k``: session 1 on scans ``0 .. k-1``, then session 2 on scans ``k ..``
  from session 1's saved atlas; session 2's ``trajectory.tum`` holds both sessions;
* for each kidnap scan ``k``: the log without scans ``k .. k+gap-1``, the odometry across the
  gap showing no motion (the robot was carried).

Each run is scored on the log's relations (Kümmerle's metric, the exactly matched relations:
both ends within the tolerance of a pose) and its maps counted from ``summary.json``. A
kidnapped run and the uncut run it is compared with are both scored on the relations with
neither end among the removed scans (no kidnapped run has a pose there). The log's pose fields
are never read: the cut copies hold them as they are, and the pipeline reads them only as
the reference it does not use.
"""

from __future__ import annotations

import gzip
import json
from collections.abc import Callable, Sequence
from concurrent.futures import ProcessPoolExecutor
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

from slamrt.errors import DataError
from slamrt.eval.relations import INTEL_TIME_OFFSET, score_relations
from slamrt.io.relations import Relations, read_relations
from slamrt.io.trajectory import read_tum

#: The split scans and kidnap scans the issue asks for.
SPLITS = tuple(range(100, 851, 50))
KIDNAPS = tuple(range(100, 801, 100))


@dataclass
class SplitRow:
    """One cut run: ``kind`` ``split`` or ``kidnap`` at scan ``scan``.

    ``error`` and ``reference`` are the exactly matched relations' mean translation error (m)
    of the cut run and of the uncut run on the same relations; ``ratio`` their quotient.
    ``lost`` (kidnappings): the step at which the chart went to ``Idle`` at the first frame
    after the gap (within five steps), None when the loss was never flagged;
    ``relocalized_step``: the first step ``Localized`` was entered (a split's session 2) or
    entered after ``lost`` (a kidnapping).
    """

    kind: str
    scan: int
    maps: int
    error: float
    reference: float
    ratio: float
    relocalized_step: int | None
    lost: int | None = None


def read_log_lines(path: Path) -> list[str]:
    """The lines of a CARMEN log, gzipped or not."""
    opener = gzip.open if path.suffix == ".gz" else open
    try:
        with opener(path, "rt", encoding="utf-8", errors="replace") as f:
            return f.readlines()
    except OSError as exc:
        raise DataError(f"{path}: cannot read the log ({exc})") from exc


def write_split(lines: Sequence[str], target: Path, start: int, stop: int) -> Path:
    """Scans ``start .. stop-1`` of a CARMEN log's ``lines`` (and its PARAM lines)."""
    out, scan = [], -1
    for line in lines:
        kind = line.split(" ", 1)[0]
        if kind == "FLASER":
            scan += 1
        if kind == "PARAM" or start <= scan < stop:
            out.append(line)
    target.write_text("".join(out), encoding="utf-8")
    return target


def write_kidnap(lines: Sequence[str], target: Path, start: int, stop: int) -> Path:
    """The log without scans ``start .. stop-1`` and no odometry motion across the gap: the
    lines after the ODOM line that re-anchors on scan ``start - 1`` up to scan ``stop`` are
    left out."""
    out, scan, dropping, anchored = [], -1, False, False
    for line in lines:
        kind = line.split(" ", 1)[0]
        if kind == "FLASER":
            scan += 1
            if scan == stop:
                dropping = False
            anchored = False
        if dropping:
            continue
        out.append(line)
        if kind == "ODOM" and scan == start - 1 and not anchored:
            anchored, dropping = True, True
    target.write_text("".join(out), encoding="utf-8")
    return target


def _scan_times(lines: Sequence[str]) -> list[float]:
    times = []
    for n, line in enumerate(lines, 1):
        if line.startswith("FLASER "):
            fields = line.split()
            try:
                times.append(float(fields[int(fields[1]) + 8]))
            except (ValueError, IndexError) as exc:
                raise DataError(f"line {n}: a FLASER line without a timestamp") from exc
    return times


def _outside(relations: Relations, start: float, stop: float) -> Relations:
    t1, t2 = relations.t1 - INTEL_TIME_OFFSET, relations.t2 - INTEL_TIME_OFFSET
    keep = ~(((t1 >= start) & (t1 < stop)) | ((t2 >= start) & (t2 < stop)))
    return Relations(
        relations.t1[keep], relations.t2[keep], relations.deltas[keep], relations.lines[keep]
    )


def _exact(run_dir: Path, relations: Relations) -> float:
    estimate = read_tum(run_dir / "trajectory.tum")
    return score_relations(estimate, relations, time_offset=INTEL_TIME_OFFSET).exact_trans_mean


def _maps(run_dir: Path) -> int:
    return int(json.loads((run_dir / "summary.json").read_text(encoding="utf-8"))["maps"])


def _entered(run_dir: Path) -> list[tuple[int, list[str]]]:
    out = []
    for line in (run_dir / "trace.jsonl").read_text(encoding="utf-8").splitlines():
        record = json.loads(line) if line else {}
        if record.get("entered"):
            out.append((int(record["step"]), list(record["entered"])))
    return out


def _first_localized(run_dir: Path, after: int = -1) -> int | None:
    return next((s for s, states in _entered(run_dir) if s > after and "Localized" in states), None)


def _lost_at(run_dir: Path, after: float) -> int | None:
    """The step the chart went to ``Idle``, from the step before the first frame at or after
    time ``after`` (the first after the gap; the reader may skip scans, so it is found by its
    time, not its scan number) to five steps after it."""
    cut = None
    for line in (run_dir / "trace.jsonl").read_text(encoding="utf-8").splitlines():
        record = json.loads(line) if line else {}
        if record.get("time") is not None and float(record["time"]) >= after - 1e-6:
            cut = int(record["step"])
            break
    if cut is None:
        return None
    return next((s for s, e in _entered(run_dir) if cut - 1 <= s <= cut + 5 and "Idle" in e), None)


def _run(data: Path, out: Path, atlas: Path | None) -> Path:
    from slamrt.pipeline import run

    run(data, output_dir=out, plot=False, atlas_dir=atlas)
    return out


def _split_job(lines: list[str], folder: Path, scan: int) -> Path:
    first = write_split(lines, folder / f"split{scan}-s1.log", 0, scan)
    second = write_split(lines, folder / f"split{scan}-s2.log", scan, 10**9)
    one = _run(first, folder / f"split{scan}-one", None)
    return _run(second, folder / f"split{scan}-two", one / "atlas")


def _kidnap_job(lines: list[str], folder: Path, scan: int, gap: int) -> Path:
    cut = write_kidnap(lines, folder / f"kidnap{scan}.log", scan, scan + gap)
    return _run(cut, folder / f"kidnap{scan}", None)


def run_splits(
    log: Path,
    relations_file: Path,
    output: Path,
    *,
    splits: Sequence[int] = SPLITS,
    kidnaps: Sequence[int] = KIDNAPS,
    gap: int = 60,
    jobs: int = 1,
    on_row: Callable[[SplitRow], None] | None = None,
) -> list[SplitRow]:
    """Run the uncut log, every split and every kidnapping (see the module docstring)."""
    lines = read_log_lines(log)
    times = _scan_times(lines)
    for scan, end in [*((k, k) for k in splits), *((k, k + gap) for k in kidnaps)]:
        if not 0 < scan <= end < len(times):
            raise DataError(f"{log}: scan {end} is outside the log's {len(times)} scans")
    relations = read_relations(relations_file)
    output.mkdir(parents=True, exist_ok=True)
    rows: list[SplitRow] = []
    with ProcessPoolExecutor(max_workers=max(1, jobs)) as pool:
        uncut = pool.submit(_run, log, output / "uncut", None)
        split_runs = {k: pool.submit(_split_job, lines, output, k) for k in splits}
        kidnap_runs = {k: pool.submit(_kidnap_job, lines, output, k, gap) for k in kidnaps}
        single = uncut.result()
        whole = _exact(single, relations)
        for k, future in split_runs.items():
            out = future.result()
            error = _exact(out, relations)
            row = SplitRow("split", k, _maps(out), error, whole, error / whole, None)
            row.relocalized_step = _first_localized(out)
            rows.append(row)
            if on_row is not None:
                on_row(row)
        for k, future in kidnap_runs.items():
            out = future.result()
            kept = _outside(relations, times[k], times[k + gap])
            error, reference = _exact(out, kept), _exact(single, kept)
            row = SplitRow("kidnap", k, _maps(out), error, reference, error / reference, None)
            row.lost = _lost_at(out, times[k + gap])
            row.relocalized_step = None if row.lost is None else _first_localized(out, row.lost)
            rows.append(row)
            if on_row is not None:
                on_row(row)
    doc = [asdict(r) for r in rows]
    (output / "splits.json").write_text(json.dumps(doc, indent=1), encoding="utf-8")
    return rows


def markdown(rows: Sequence[SplitRow]) -> str:
    """The rows as a markdown table."""
    out = [
        "| run | scan | maps | exact relations m | uncut m | ratio | Idle at | Localized at |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        step = "-" if r.relocalized_step is None else str(r.relocalized_step)
        lost = "" if r.kind == "split" else ("never" if r.lost is None else str(r.lost))
        out.append(
            f"| {r.kind} | {r.scan} | {r.maps} | {r.error:.4f} | {r.reference:.4f} | "
            f"{r.ratio:.2f} | {lost} | {step} |"
        )
    ratios = np.array([r.ratio for r in rows]) if rows else np.zeros(0)
    if len(ratios):
        one = sum(r.maps == 1 for r in rows)
        out.append("")
        out.append(
            f"{one} of {len(rows)} runs end as one map; ratio <= 1.2 in "
            f"{int((ratios <= 1.2).sum())} of {len(rows)} (worst {ratios.max():.2f})."
        )
    return "\n".join(out) + "\n"
