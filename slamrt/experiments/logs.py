"""The real-log benchmark: run CARMEN logs with the default configuration and score each.

Every log runs in its own process (:mod:`slamrt.experiments.log_worker`), so its CPU time and
peak memory are its own (``os.wait4`` returns the child's resource usage) and a run that dies
costs only its own row. After a run, the log's reference poses (the GMapping poses of the
corrected logs, evaluation only: :mod:`slamrt.experiments.log_scoring`) score its trajectory:
APE after a 2D rotation and translation fit, and RPE over consecutive pairs.

A run that ends with several maps keeps each map in its own frame, so one fit over all poses
would mix frames: then only the map with the most poses is scored, and the row says so
(``scored``: ``"all"`` or ``"largest map (id <id>) of <M>"``).

The saved atlas's closures and relocalizations are compared with the reference too
(:func:`~slamrt.experiments.log_scoring.closure_errors`): ``wrong_merges`` counts those left
more than 1 m off the reference's relative pose of their nodes, ``wrong_merge_max_m`` is the
largest error of any closure (m), ``closures`` how many were compared.
"""

from __future__ import annotations

import json
import os
import re
import subprocess
import sys
import time
from collections.abc import Callable, Sequence
from concurrent.futures import ThreadPoolExecutor, as_completed
from pathlib import Path
from typing import Any

from slamrt.errors import ConfigError, DataError, SlamrtError
from slamrt.experiments.log_scoring import (
    choose_clock,
    closure_errors,
    read_reference,
    score,
    trace_counts,
    wrong_merges,
)
from slamrt.experiments.log_worker import BENCH_DIR
from slamrt.io.trajectory import Trajectory, read_tum
from slamrt.mapstore import MapStore

#: The table's columns: (key of a row, heading).
COLUMNS = (
    ("log", "log"),
    ("scans", "scans"),
    ("posed_pct", "posed %"),
    ("maps", "maps"),
    ("losses", "losses"),
    ("corrupted_map", "CorruptedMap"),
    ("wrong_merges", "wrong merges"),
    ("wrong_merge_max_m", "closure max off m"),
    ("scored", "scored"),
    ("ape_rmse", "APE rmse m"),
    ("ape_max", "APE max m"),
    ("rpe_rmse", "RPE rmse m"),
    ("cpu_s", "CPU s"),
    ("peak_mb", "peak MB"),
    ("status", "status"),
)


def log_name(path: Path) -> str:
    """A short name of a log: its file name without ``.gz``, ``.log`` and ``-corrected``."""
    name = path.name
    for suffix in (".gz", ".log", ".clf", ".carmen"):
        name = name.removesuffix(suffix)
    return name.removesuffix("-corrected") or path.name


def _names(logs: Sequence[Path]) -> list[str]:
    """Unique output folder names, one per log (``name-2`` for a second log of that name)."""
    seen: dict[str, int] = {}
    names = []
    for log in logs:
        base = re.sub(r"[^A-Za-z0-9._-]", "_", log_name(log))
        seen[base] = seen.get(base, 0) + 1
        names.append(base if seen[base] == 1 else f"{base}-{seen[base]}")
    return names


def run_worker(log: Path, output: Path) -> dict[str, Any]:
    """Run one log in a child process; its exit code, CPU seconds and peak memory (MB)."""
    output.mkdir(parents=True, exist_ok=True)
    started = time.perf_counter()
    with (
        open(output / "worker.out", "wb") as out,
        open(output / "worker.err", "wb") as err,
    ):
        child = subprocess.Popen(
            [sys.executable, "-m", "slamrt.experiments.log_worker", str(log), str(output)],
            stdout=out,
            stderr=err,
            stdin=subprocess.DEVNULL,
        )
        _, status, usage = os.wait4(child.pid, 0)
        child.returncode = os.waitstatus_to_exitcode(status)
    return {
        "exit_code": child.returncode,
        "wall_s": time.perf_counter() - started,
        "cpu_s": usage.ru_utime + usage.ru_stime,
        "peak_mb": usage.ru_maxrss / 1024.0,  # kilobytes on Linux
    }


def _last_error(output: Path) -> str:
    """The last line the child wrote on stderr (a traceback's message), or ''."""
    try:
        lines = (output / "worker.err").read_text(encoding="utf-8", errors="replace").splitlines()
    except OSError:
        return ""
    lines = [line for line in lines if line.strip()]
    return lines[-1].strip() if lines else ""


def _map_trajectories(bench: Path, maps: dict[str, int]) -> dict[str, Trajectory]:
    return {
        map_id: read_tum(bench / f"map_{map_id}.tum")
        for map_id in maps
        if (bench / f"map_{map_id}.tum").is_file()
    }


def score_run(log: Path, output: Path, run: dict[str, Any]) -> dict[str, Any]:
    """The row of one finished run: counts from its outputs, APE and RPE against the log."""
    row: dict[str, Any] = {"log": log_name(log), "path": str(log), "output": str(output), **run}
    row.update(scans=None, posed=0, posed_pct=None, maps=None, scored=None, clock=None)
    row.update(losses=None, corrupted_map=None, final=False, error=None, matched=0)
    row.update(ape_rmse=None, ape_max=None, ape_mean=None, rpe_rmse=None, rpe_mean=None)
    row.update(closures=None, wrong_merges=None, wrong_merge_max_m=None)
    try:
        worker = json.loads((output / BENCH_DIR / "worker.json").read_text(encoding="utf-8"))
    except (OSError, json.JSONDecodeError):
        worker = {"error": _last_error(output) or f"worker exited with {run['exit_code']}"}
    row["error"] = worker.get("error")
    if (output / "trace.jsonl").is_file():
        counts = trace_counts(output / "trace.jsonl")
        row.update(losses=counts["losses"], corrupted_map=counts["corrupted_map"])
        row.update(final=counts["final"])
    try:
        reference = read_reference(log)
    except DataError as exc:
        row["error"] = row["error"] or str(exc)
        row["status"] = status(row)
        return row
    row["scans"] = len(reference)
    if MapStore(output / "atlas").exists():
        errors = closure_errors(MapStore(output / "atlas").load().graph, reference)
        row.update(closures=len(errors), wrong_merges=len(wrong_merges(errors)))
        row["wrong_merge_max_m"] = max((e.metres for e in errors), default=None)
    maps = worker.get("maps") or {}
    trajectories = _map_trajectories(output / BENCH_DIR, maps)
    if trajectories:
        row["maps"] = len(trajectories)
        row["posed"] = sum(len(t) for t in trajectories.values())
        row["posed_pct"] = 100.0 * row["posed"] / len(reference)
        if len(trajectories) == 1:
            (scored_id,) = trajectories
            row["scored"] = "all"
        else:
            scored_id = max(trajectories, key=lambda m: (len(trajectories[m]), -int(m)))
            row["scored"] = f"largest map (id {scored_id}) of {len(trajectories)}"
        estimate = trajectories[scored_id]
        clock = choose_clock(reference, estimate.timestamps)
        result = score(estimate, reference.trajectory(clock))
        row.update(clock=clock, matched=result["matched"])
        if result["ape"] is not None:
            ape = result["ape"]
            row.update(ape_rmse=ape["rmse"], ape_max=ape["max"], ape_mean=ape["mean"])
            row.update(rpe_rmse=result["rpe"]["rmse"], rpe_mean=result["rpe"]["mean"])
    row["status"] = status(row)
    return row


def status(row: dict[str, Any]) -> str:
    """``ok`` (exit 0, Final reached), or what went wrong, shortly."""
    if row.get("exit_code") not in (0, None):
        code = row["exit_code"]
        return f"exit {code}" + (" (signal)" if code < 0 else "")
    if row.get("error"):
        return "error"
    return "ok" if row.get("final") else "no Final"


def run_logs(
    logs: Sequence[Path],
    output: Path,
    *,
    jobs: int = 1,
    done: Callable[[dict[str, Any]], None] | None = None,
) -> dict[str, Any]:
    """Run and score every log; the benchmark document (rows in the order of ``logs``).

    Args:
        logs: CARMEN logs (corrected: their scan poses are the reference).
        output: the results folder; each log's run goes to ``output/<name>/``, the document
            to ``output/logs.json`` and the rows, as runs end, to ``output/rows.jsonl``.
        jobs: logs run at the same time (peak memory adds up).
        done: called with each row as its run ends.

    Raises:
        ConfigError: no log, a log that is not a file, or ``jobs`` below 1.
    """
    if not logs:
        raise ConfigError("give at least one CARMEN log")
    if jobs < 1:
        raise ConfigError(f"--jobs must be at least 1, got {jobs}")
    for log in logs:
        if not Path(log).is_file():
            raise ConfigError("not a file", path=log)
    output.mkdir(parents=True, exist_ok=True)
    (output / "rows.jsonl").write_text("", encoding="utf-8")
    started = time.perf_counter()
    folders = [output / name for name in _names(logs)]

    def one(log: Path, folder: Path) -> dict[str, Any]:
        run = run_worker(log, folder)
        try:
            return score_run(log, folder, run)
        except SlamrtError as exc:  # an unreadable output: a row that says so
            return {"log": log_name(log), "path": str(log), **run, "error": str(exc)}

    rows: dict[int, dict[str, Any]] = {}
    with ThreadPoolExecutor(max_workers=jobs) as pool:
        futures = {
            pool.submit(one, Path(log), folder): k
            for k, (log, folder) in enumerate(zip(logs, folders, strict=True))
        }
        for future in as_completed(futures):
            row = future.result()
            row.setdefault("status", status(row))
            rows[futures[future]] = row
            with open(output / "rows.jsonl", "a", encoding="utf-8") as stream:
                stream.write(json.dumps(row) + "\n")
            if done is not None:
                done(row)
    doc = {
        "logs": [rows[k] for k in range(len(logs))],
        "columns": dict(COLUMNS),
        "jobs": jobs,
        "seconds": time.perf_counter() - started,
    }
    (output / "logs.json").write_text(json.dumps(doc, indent=1), encoding="utf-8")
    return doc


def cell(row: dict[str, Any], key: str) -> str:
    """A row's value as the table prints it."""
    value = row.get(key)
    if value is None:
        return "-"
    if key == "posed_pct":
        return f"{row['posed']} ({value:.0f}%)"
    if key in ("ape_rmse", "ape_max", "rpe_rmse", "wrong_merge_max_m"):
        return f"{value:.3f}"
    if key in ("cpu_s", "peak_mb"):
        return f"{value:.0f}"
    return str(value)


def markdown(doc: dict[str, Any]) -> str:
    """The rows as a Markdown table."""
    lines = [
        "| " + " | ".join(head for _, head in COLUMNS) + " |",
        "|" + "---|" * len(COLUMNS),
    ]
    for row in doc["logs"]:
        lines.append("| " + " | ".join(cell(row, key) for key, _ in COLUMNS) + " |")
    return "\n".join(lines) + "\n"
