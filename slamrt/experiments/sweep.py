"""Robustness sweep: random variants of the scenarios, every chart on every variant.

A variant is ``randomize(scenario, seed)`` (kidnap points, failure lengths, noise, start
places; see :mod:`slamrt.sim.randomize`). One task is one chart on one variant: it simulates
the variant with the sweep's sensor (``laser2d`` or ``lidar3d``) into a scratch folder, runs
the chart on all its sessions with the experiments' components for that sensor and reports
whether every session's final atlas is topologically correct. Tasks run on local cores
(``concurrent.futures.ProcessPoolExecutor``) or on a Dask scheduler (``dask.distributed``,
the optional extra ``slamrt[dask]``, imported only when asked for).

:func:`claim_output` locks a sweep's output folder for the sweep's life (an advisory lock on
``.sweep.lock``, released when its handle closes or the process ends, however it ends), so a
second sweep into the same folder is refused instead of interleaving ``runs.jsonl``.
"""

from __future__ import annotations

import os
import shutil
import tempfile
import time
from collections.abc import Callable, Iterable, Sequence
from concurrent.futures import ProcessPoolExecutor, as_completed
from dataclasses import dataclass
from pathlib import Path
from typing import IO, Any

from slamrt.errors import ConfigError, SlamrtError
from slamrt.experiments.table2 import CHARTS
from slamrt.sim.randomize import randomize
from slamrt.sim.scenario import Scenario, load_scenario

SCENARIOS = ("case_study", "kidnap")
LOCK_FILE = ".sweep.lock"


def claim_output(folder: str | Path) -> IO[str]:
    """Lock ``folder`` (created) for one sweep: the lock holds while the returned handle is
    open (close it, or let it go with the process).

    Raises:
        ConfigError: another process holds the folder (its pid is named).
    """
    import fcntl  # POSIX; the sweep's workers run there too

    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    lock = folder / LOCK_FILE
    handle = open(lock, "a+", encoding="utf-8")  # noqa: SIM115 - the caller holds it
    try:
        fcntl.flock(handle.fileno(), fcntl.LOCK_EX | fcntl.LOCK_NB)
    except OSError as exc:
        handle.seek(0)
        owner = handle.read().strip() or "unknown"
        handle.close()
        raise ConfigError(
            f"{folder} is the output folder of a sweep still running (pid {owner}, lock "
            f"{lock}): give another --output"
        ) from exc
    handle.seek(0)
    handle.truncate()
    handle.write(f"{os.getpid()}\n")
    handle.flush()
    return handle


@dataclass(frozen=True)
class SweepTask:
    """One chart on one random variant of one scenario."""

    scenario: Scenario
    seed: int
    chart: str
    keep_dir: str | None = None  # keep the run's files here (default: a scratch folder)
    config: str | None = None  # a TOML config of the components (default: the sensor's)
    sensor: str = "laser2d"  # the simulated sensor: laser2d or lidar3d


def run_task(task: SweepTask) -> dict[str, Any]:
    """Simulate the variant, run the chart, judge the maps (top level: picklable for workers)."""
    from slamrt.experiments.runner import run_chart, simulate_into

    started = time.perf_counter()
    folder = Path(task.keep_dir) if task.keep_dir else Path(tempfile.mkdtemp(prefix="slamrt-"))
    out: dict[str, Any] = {"scenario": task.scenario.name, "seed": task.seed, "chart": task.chart,
                           "sensor": task.sensor}  # fmt: skip
    try:
        variant = randomize(task.scenario, task.seed)
        simulate_into(variant, folder / "data", task.sensor)
        run = run_chart(folder / "data", task.chart, folder / task.chart, config=task.config)
        out["correct"] = run.topologically_correct
        out["reasons"] = [r for s in run.sessions for r in s.topology.reasons]
        out["coverage"] = run.sessions[-1].topology.coverage if run.sessions else 0.0
        out["error"] = next((s.error for s in run.sessions if s.error), None)
    except SlamrtError as exc:
        out.update(correct=False, reasons=[], error=str(exc))
    finally:
        if not task.keep_dir:
            shutil.rmtree(folder, ignore_errors=True)
    out["seconds"] = round(time.perf_counter() - started, 2)
    return out


def make_tasks(
    seeds: int,
    *,
    charts: Sequence[str] = CHARTS,
    scenarios: Sequence[Scenario | str] = SCENARIOS,
    first_seed: int = 0,
    keep_dir: str | Path | None = None,
    config: str | None = None,
    sensor: str = "laser2d",
) -> list[SweepTask]:
    """Every chart on seeds ``first_seed .. first_seed + seeds - 1`` of every scenario."""
    loaded = [load_scenario(s) if isinstance(s, str | Path) else s for s in scenarios]
    tasks = []
    for seed in range(first_seed, first_seed + seeds):  # seed by seed: a partial sweep is even
        for sc in loaded:
            for chart in charts:
                keep = None
                if keep_dir is not None:
                    keep = str(Path(keep_dir) / f"{sc.name}-{seed}-{chart}")
                tasks.append(SweepTask(sc, seed, chart, keep, config, sensor))
    return tasks


def _local(tasks: list[SweepTask], jobs: int, done: Callable[[dict], None] | None) -> list[dict]:
    if jobs <= 1:
        results = []
        for task in tasks:
            results.append(run_task(task))
            if done is not None:
                done(results[-1])
        return results
    results = []
    with ProcessPoolExecutor(max_workers=jobs) as pool:
        futures = [pool.submit(run_task, t) for t in tasks]
        for future in as_completed(futures):
            results.append(future.result())
            if done is not None:
                done(results[-1])
    return results


def _dask(address: str, tasks: list[SweepTask], done: Callable[[dict], None] | None) -> list[dict]:
    try:
        from distributed import Client
        from distributed import as_completed as dask_completed
    except ImportError as exc:
        raise ConfigError(
            "--dask needs dask.distributed: pip install 'slamrt[dask]' (dask and distributed)"
        ) from exc
    results = []
    try:
        client = Client(address, timeout=30)
    except (OSError, TimeoutError) as exc:
        raise ConfigError(f"cannot reach the Dask scheduler at {address!r}: {exc}") from exc
    with client:
        futures = client.map(run_task, tasks, pure=False)
        for future in dask_completed(futures):
            results.append(future.result())
            if done is not None:
                done(results[-1])
    return results


def summarize(
    seeds: int, results: Iterable[dict[str, Any]], sensor: str = "laser2d"
) -> dict[str, Any]:
    """``{"seeds": N, "sensor": ..., "charts": {name: {"runs": n, "correct": k}}, ...}``."""
    charts: dict[str, dict[str, Any]] = {}
    per_scenario: dict[str, dict[str, dict[str, int]]] = {}
    failures = []
    results_list = list(results)
    for r in sorted(results_list, key=lambda r: (r["chart"], r["scenario"], r["seed"])):
        c = charts.setdefault(r["chart"], {"runs": 0, "correct": 0})
        c["runs"] += 1
        c["correct"] += int(bool(r["correct"]))
        s = per_scenario.setdefault(r["scenario"], {}).setdefault(
            r["chart"], {"runs": 0, "correct": 0}
        )
        s["runs"] += 1
        s["correct"] += int(bool(r["correct"]))
        if r.get("error"):
            failures.append({k: r[k] for k in ("scenario", "seed", "chart", "error")})
    coverage: dict[str, list[float]] = {}
    for r in results_list:
        coverage.setdefault(r["chart"], []).append(float(r.get("coverage", 0.0)))
    for name, c in charts.items():
        c["share"] = round(c["correct"] / c["runs"], 4) if c["runs"] else 0.0
        values = coverage.get(name, [])
        c["mean_coverage"] = round(sum(values) / len(values), 4) if values else 0.0
    return {"seeds": seeds, "sensor": sensor, "charts": charts, "scenarios": per_scenario,
            "errors": failures}  # fmt: skip


def run_sweep(
    seeds: int,
    *,
    jobs: int = 1,
    dask: str | None = None,
    charts: Sequence[str] = CHARTS,
    scenarios: Sequence[Scenario | str] = SCENARIOS,
    first_seed: int = 0,
    keep_dir: str | Path | None = None,
    config: str | None = None,
    done: Callable[[dict], None] | None = None,
    sensor: str = "laser2d",
) -> dict[str, Any]:
    """Run every task of the sweep (locally on ``jobs`` processes, or on ``dask``)."""
    from slamrt.experiments.runner import chart_file, check_sensor

    check_sensor(sensor)
    if seeds < 1:
        raise ConfigError(f"--seeds must be at least 1, got {seeds}")
    if jobs < 1:
        raise ConfigError(f"--jobs must be at least 1, got {jobs}")
    for chart in charts:
        chart_file(chart)  # unknown names fail before any run
    tasks = make_tasks(
        seeds,
        charts=charts,
        scenarios=scenarios,
        first_seed=first_seed,
        keep_dir=keep_dir,
        config=config,
        sensor=sensor,
    )
    started = time.perf_counter()
    results = _dask(dask, tasks, done) if dask else _local(tasks, jobs, done)
    summary = summarize(seeds, results, sensor)
    summary["seconds"] = round(time.perf_counter() - started, 1)
    summary["runs"] = sorted(results, key=lambda r: (r["scenario"], r["seed"], r["chart"]))
    return summary
