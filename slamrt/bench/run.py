"""``slamrt bench run DATA``: the whole default pipeline against bare KISS-ICP, same frames.

The data's measurements are read once into memory. In each of ``repeat`` runs, a
:class:`~slamrt.session.Session` (the configuration of ``slamrt run``: every role's component,
the chart, the JSON-lines trace, mid-run checkpoints and the final save of the atlas, written
into a temporary output folder) and a bare ``KissICP.register_frame`` loop (the same points, the
KISS-ICP config the run's tracker builds, ``KissIcpTracker.kiss_config``, and the same odometry
prior, ``last_delta``) step through the frames in lockstep, each frame first into one and then
into the other (the order alternates from frame to frame), each call timed on its own, so a busy
machine slows both alike. Per run:

- ``pipeline_s`` / ``bare_s``: wall seconds of the frame steps (``Session.step``) and of the bare
  loop; ``ratio`` = ``bare_s / pipeline_s`` (the pipeline's frame rate as a fraction of bare
  KISS-ICP's), computed per run; ``ratio_cpu`` the same on CPU seconds (``time.process_time``,
  every thread of the process);
- ``final_s``: the end of the run (``Session.close``: ``interrupt``, the chart's ``Final``
  with its refinement and the fsynced final save, the outputs), outside the frame loop;
  ``ratio_with_final`` counts it in the pipeline's time;
- ``latency``: the pipeline's frame latency (one ``Session.step``, wall) p50 / p99 / max in
  milliseconds, and the bare loop's (``bare_latency``); ``cpu_latency``: the same on the CPU
  time of each step (every thread of the process), which a busy machine inflates less;
- ``slowest``: the slowest 1% of the frames by wall latency (at least one), each with its
  milliseconds, its CPU milliseconds and the milliseconds of each role in it (the roles above
  :data:`SLOW_ROLE_MS` only), slowest first; ``slowest_roles``: each role's share of the wall
  time of those frames (what stalls the slowest frames);
- ``roles``: seconds spent in each role's operations during the frame loop, from the run's own
  timing wrapper of the component set (:class:`~slamrt.runresult.TimedComponents`, the
  wrapper every ``slamrt run`` reports in ``summary.json``; it does not change what the
  components compute), each with its ``share`` of ``pipeline_s`` and the most it took in one
  frame (``frame_max_ms``); ``engine`` is the rest (the chart interpreter and the trace);
- ``peak_rss_mb``: the process's resident-memory high-water mark during the run (Linux:
  ``VmHWM`` reset before each run through ``/proc/self/clear_refs``, after the memory freed
  before it (by the previous run, or by whatever ran earlier in the process) is collected and
  given back (``gc.collect``, ``malloc_trim``), so each run's own peak; elsewhere, or where the
  reset is refused, the process's peak so far; ``peak_of_run`` says which). It includes the
  bare loop and all the run starts from: ``start_rss_mb``, the resident memory (``VmRSS``) just
  after that reset (the frames held in memory, the opened session, the process's own). The
  mark never falls while the run goes on, so ``peak_rss_mb >= start_rss_mb``; the result's
  ``frames_rss_mb`` is the first run's ``start_rss_mb``, so its ``peak_rss_mb`` is at least
  that too (NaN where ``/proc/self/status`` is missing).

``sparse_solver`` names the pose graph's sparse factorisation in use
(:func:`slamrt.posegraph.linear.solver_name`: ``cholmod`` when scikit-sparse is installed, else
``superlu``): the two round differently, so a run's poses, and what the chart does after, can
differ with it; compare benches and runs made with the same one.

The result's figures are medians over the runs (``max_ms`` of the latencies, ``frame_max_ms``
and ``peak_rss_mb``: the largest over the runs); ``runs`` keeps every run's figures.
"""

from __future__ import annotations

import ctypes
import gc
import json
import math
import resource
import statistics
import sys
import tempfile
import time
from collections import defaultdict
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Annotated, Any

import numpy as np
import typer
from pydantic import ValidationError

from slamrt.config import SlamrtConfig, load_config
from slamrt.config.model import ComponentConfig
from slamrt.errors import SlamrtError
from slamrt.io.sources import open_source
from slamrt.mapstore.settings import StoreDurability
from slamrt.measurement import Measurement
from slamrt.posegraph.linear import solver_name

#: Name of the time outside the components' operations in ``roles``.
ENGINE = "engine"

#: Share of a run's frames listed in ``slowest`` (at least one).
SLOWEST_SHARE = 0.01

#: Roles taking less than this (ms) in a slow frame are left out of its ``roles``.
SLOW_ROLE_MS = 0.5


@dataclass(frozen=True)
class Latency:
    """Frame latency, milliseconds of wall time per frame."""

    p50_ms: float
    p99_ms: float
    max_ms: float

    @classmethod
    def of(cls, seconds: list[float]) -> Latency:
        """The percentiles of per-frame ``seconds``."""
        ms = np.asarray(seconds, dtype=float) * 1000.0
        return cls(float(np.percentile(ms, 50)), float(np.percentile(ms, 99)), float(np.max(ms)))


@dataclass(frozen=True)
class SlowFrame:
    """One of a run's slowest frames: its index, wall and CPU milliseconds, and the
    milliseconds of each role in it (:data:`SLOW_ROLE_MS` or more; ``engine``: the rest)."""

    frame: int
    ms: float
    cpu_ms: float
    roles: dict[str, float]


def slowest_frames(
    wall: list[float], cpu: list[float], roles: list[dict[str, float]]
) -> list[SlowFrame]:
    """The slowest :data:`SLOWEST_SHARE` of frames (at least one) by ``wall`` seconds, slowest
    first (ties: the earlier frame), from per-frame wall, CPU and per-role seconds."""
    count = max(1, int(math.ceil(SLOWEST_SHARE * len(wall))))
    order = sorted(range(len(wall)), key=lambda k: (-wall[k], k))[:count]
    out = []
    for k in order:
        ms = {role: 1000.0 * v for role, v in sorted(roles[k].items())}
        rest = 1000.0 * wall[k] - sum(ms.values())
        kept = {role: v for role, v in ms.items() if v >= SLOW_ROLE_MS}
        if rest >= SLOW_ROLE_MS:
            kept[ENGINE] = rest
        out.append(SlowFrame(k, 1000.0 * wall[k], 1000.0 * cpu[k], kept))
    return out


def slow_shares(frames: list[SlowFrame]) -> dict[str, float]:
    """Each role's share of the wall time of ``frames`` (largest first)."""
    total = sum(f.ms for f in frames)
    sums: dict[str, float] = defaultdict(float)
    for f in frames:
        for role, ms in f.roles.items():
            sums[role] += ms
    share = 1.0 / total if total > 0 else 0.0
    return {role: v * share for role, v in sorted(sums.items(), key=lambda item: -item[1])}


@dataclass(frozen=True)
class RoleTime:
    """Seconds in one role's operations during the frame loop, and their share of it."""

    seconds: float
    share: float
    calls: int
    #: the most milliseconds the role took in one frame
    frame_max_ms: float = 0.0
    operations: dict[str, float] = field(default_factory=dict)


@dataclass(frozen=True)
class RunOnce:
    """One lockstep run of the pipeline and bare KISS-ICP (see the module docstring)."""

    pipeline_s: float
    bare_s: float
    pipeline_cpu_s: float
    bare_cpu_s: float
    final_s: float
    ratio: float
    ratio_cpu: float
    ratio_with_final: float
    latency: Latency
    bare_latency: Latency
    roles: dict[str, RoleTime]
    peak_rss_mb: float
    peak_of_run: bool
    states: list[str]
    start_rss_mb: float = math.nan
    cpu_latency: Latency | None = None
    slowest: list[SlowFrame] = field(default_factory=list)


@dataclass(frozen=True)
class RunBench:
    """Medians over the runs of :class:`RunOnce`'s figures (see the module docstring)."""

    data: str
    frames: int
    dimension: int
    repeat: int
    durability: str
    sparse_solver: str
    ratio: float
    ratio_cpu: float
    ratio_with_final: float
    pipeline_fps: float
    bare_fps: float
    pipeline_cpu_s: float
    bare_cpu_s: float
    final_s: float
    latency: Latency
    bare_latency: Latency
    roles: dict[str, RoleTime]
    peak_rss_mb: float
    frames_rss_mb: float
    runs: list[RunOnce]
    cpu_latency: Latency | None = None
    slowest_roles: dict[str, float] = field(default_factory=dict)

    def as_json(self) -> dict[str, Any]:
        """The result as plain JSON values."""
        return asdict(self)


def _reset_peak_rss() -> bool:
    """Return freed memory to the system and reset the process's RSS high-water mark (Linux);
    whether the mark could be reset."""
    gc.collect()
    try:  # glibc keeps freed heap pages: without this, a run's peak includes the last run's
        ctypes.CDLL(None).malloc_trim(0)
    except (OSError, AttributeError):
        pass
    try:
        with open("/proc/self/clear_refs", "w", encoding="ascii") as handle:
            handle.write("5")
    except OSError:
        return False
    return True


def _status_mb(key: str) -> float | None:
    """A ``kB`` field of ``/proc/self/status`` in MB, or None where there is none."""
    try:
        with open("/proc/self/status", encoding="ascii") as handle:
            for line in handle:
                if line.startswith(key + ":"):
                    return int(line.split()[1]) / 1024.0
    except (OSError, ValueError, IndexError):
        return None
    return None


def _peak_rss_mb() -> float:
    """The RSS high-water mark in MB (``VmHWM``, else ``ru_maxrss``)."""
    peak = _status_mb("VmHWM")
    if peak is not None:
        return peak
    maxrss = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    return maxrss / (1 << 20) if sys.platform == "darwin" else maxrss / 1024.0


def _roles(
    seconds: dict[str, float],
    calls: dict[str, int],
    frame_max: dict[str, float],
    loop_s: float,
    configured: tuple[str, ...],
) -> dict[str, RoleTime]:
    """Per-role sums of ``role.operation`` seconds, with the engine's rest, as shares; every
    ``configured`` role is listed (with 0 calls when the chart never called it)."""
    by_role: dict[str, dict[str, float]] = {role: {} for role in configured}
    counts: dict[str, int] = defaultdict(int)
    for name, value in seconds.items():
        role, _, operation = name.partition(".")
        by_role.setdefault(role, {})[operation] = value
        counts[role] += calls.get(name, 0)
    share = 1.0 / loop_s if loop_s > 0 else 0.0
    roles = {
        role: RoleTime(
            sum(ops.values(), 0.0),
            sum(ops.values(), 0.0) * share,
            counts[role],
            frame_max.get(role, 0.0) * 1000.0,
            dict(ops),
        )
        for role, ops in sorted(by_role.items())
    }
    rest = max(loop_s - sum(r.seconds for r in roles.values()), 0.0)
    roles[ENGINE] = RoleTime(rest, rest * share, 0)
    return roles


def run_once(
    data: Path,
    frames: list[Measurement],
    config: SlamrtConfig,
    workdir: Path,
    data_format: str | None = None,
) -> RunOnce:
    """One lockstep run of the whole pipeline and bare KISS-ICP on ``frames``.

    The session writes its outputs (trace, checkpoints, the saved atlas) into ``workdir``.

    Raises:
        SlamrtError: the run failed (a component, the chart, the outputs).
    """
    from kiss_icp.kiss_icp import KissICP

    from slamrt.session import Session

    dimension = frames[0].dimension
    session = Session.open(
        data, output_dir=workdir, config=config, data_format=data_format, plot=False
    )
    try:
        tracker = session.components.component("tracker")
        if not hasattr(tracker, "kiss_config"):
            raise SlamrtError(
                f"bench run: the tracker plugin {type(tracker).__name__} has no kiss_config(): "
                "no KISS-ICP settings to run bare KISS-ICP with"
            )
        odometry = KissICP(tracker.kiss_config(dimension))
        empty = np.zeros(0)
        wall, cpu = time.perf_counter, time.process_time
        ours: list[float] = []
        ours_frame_cpu: list[float] = []
        frame_roles: list[dict[str, float]] = []
        bare: list[float] = []
        ours_cpu = bare_cpu = 0.0
        peak_of_run = _reset_peak_rss()
        start_rss = _status_mb("VmRSS")  # after the reset: the mark is at least this from now

        def bare_step(m: Measurement) -> None:
            nonlocal bare_cpu
            start, start_cpu = wall(), cpu()
            if m.odometry is not None:
                odometry.last_delta = m.odometry
            odometry.register_frame(m.points, empty)
            bare_cpu += cpu() - start_cpu
            bare.append(wall() - start)

        timed = session.components.seconds
        frame_max: dict[str, float] = defaultdict(float)
        for k, m in enumerate(frames):
            if k % 2:
                bare_step(m)
            before = dict(timed)
            start, start_cpu = wall(), cpu()
            session.step(m)
            ours_frame_cpu.append(cpu() - start_cpu)
            ours_cpu += ours_frame_cpu[-1]
            ours.append(wall() - start)
            in_frame: dict[str, float] = defaultdict(float)
            for name, value in timed.items():
                if value != before.get(name, 0.0):
                    in_frame[name.partition(".")[0]] += value - before.get(name, 0.0)
            for role, value in in_frame.items():
                frame_max[role] = max(frame_max[role], value)
            frame_roles.append(dict(in_frame))
            if not k % 2:
                bare_step(m)
        seconds = dict(timed)
        calls = dict(session.components.calls)
        configured = session.components.components.roles
        start = wall()
    except BaseException:
        try:
            session.close()
        except SlamrtError:
            pass  # the first failure is the one raised
        raise
    result = session.close()
    final_s = wall() - start
    peak = _peak_rss_mb()
    pipeline_s, bare_s = sum(ours), sum(bare)
    return RunOnce(
        pipeline_s=pipeline_s,
        bare_s=bare_s,
        pipeline_cpu_s=ours_cpu,
        bare_cpu_s=bare_cpu,
        final_s=final_s,
        ratio=bare_s / pipeline_s,
        ratio_cpu=bare_cpu / ours_cpu if ours_cpu > 0 else float("nan"),
        ratio_with_final=bare_s / (pipeline_s + final_s),
        latency=Latency.of(ours),
        bare_latency=Latency.of(bare),
        roles=_roles(seconds, calls, frame_max, pipeline_s, configured),
        peak_rss_mb=peak,
        peak_of_run=peak_of_run,
        states=list(result.states),
        start_rss_mb=start_rss if start_rss is not None else math.nan,
        cpu_latency=Latency.of(ours_frame_cpu),
        slowest=slowest_frames(ours, ours_frame_cpu, frame_roles),
    )


def _median_roles(runs: list[RunOnce]) -> dict[str, RoleTime]:
    names = sorted({name for run in runs for name in run.roles})
    roles = {}
    for name in names:
        present = [run.roles[name] for run in runs if name in run.roles]
        operations = sorted({op for r in present for op in r.operations})
        roles[name] = RoleTime(
            statistics.median(r.seconds for r in present),
            statistics.median(r.share for r in present),
            int(statistics.median(r.calls for r in present)),
            max(r.frame_max_ms for r in present),
            {
                op: statistics.median(r.operations.get(op, 0.0) for r in present)
                for op in operations
            },
        )
    return roles


def with_durability(config: SlamrtConfig, durability: str) -> SlamrtConfig:
    """``config`` with the map store's checkpoint ``durability`` set.

    Raises:
        SlamrtError: the map store's parameters have no ``durability``
            (:class:`~slamrt.mapstore.settings.StoreDurability`), or the value is not one.
    """
    store = config.component("map_store")
    if not isinstance(store.params, StoreDurability):
        raise SlamrtError(f"bench run: map_store plugin {store.plugin!r} has no durability setting")
    try:
        checked = StoreDurability.model_validate({"durability": durability}).durability
    except ValidationError as exc:
        raise SlamrtError(
            f"bench run: durability must be 'rename' or 'fsync', not {durability!r}"
        ) from exc
    params = store.params.model_copy(update={"durability": checked})
    components = config.components.model_copy(
        update={"map_store": ComponentConfig(plugin=store.plugin, params=params)}
    )
    return config.model_copy(update={"components": components})


def bench_run(
    data: str | Path,
    *,
    repeat: int = 3,
    config: SlamrtConfig | str | Path | None = None,
    data_format: str | None = None,
    max_frames: int | None = None,
    workdir: str | Path | None = None,
    durability: str | None = None,
) -> RunBench:
    """Bench the whole pipeline against bare KISS-ICP on ``data`` (see the module docstring).

    Args:
        data: a log, a bag or a folder of scans, as ``slamrt run`` takes it.
        repeat: lockstep runs; the figures are medians over them.
        config: a config (or the path of a TOML config); None = the default configuration.
        data_format: a reader name that overrides sniffing.
        max_frames: bench the first ``max_frames`` measurements only.
        workdir: where the runs' temporary output folders go (default: the system's
            temporary folder); its file system is the one the checkpoints are written to.
        durability: the map store's ``durability`` over the config's (``"rename"`` or
            ``"fsync"``, :class:`~slamrt.mapstore.settings.StoreDurability`); None = the
            config's.

    Raises:
        SlamrtError: bad data, config or arguments, or a failing run.
    """
    if repeat < 1:
        raise SlamrtError(f"bench run: repeat must be at least 1, not {repeat}")
    resolved = config if isinstance(config, SlamrtConfig) else load_config(config)
    if durability is not None:
        resolved = with_durability(resolved, durability)
    source = open_source(data, data_format or resolved.source.format, resolved.source.options)
    frames = list(source)
    if max_frames is not None:
        frames = frames[:max_frames]
    if not frames:
        raise SlamrtError(f"bench run: {data} has no measurements", path=data)
    runs = []
    with tempfile.TemporaryDirectory(prefix="slamrt-bench-run-", dir=workdir) as tmp:
        for k in range(repeat):
            runs.append(run_once(Path(data), frames, resolved, Path(tmp) / f"run-{k}", data_format))
    store_params = resolved.component("map_store").params
    return RunBench(
        data=str(data),
        frames=len(frames),
        dimension=frames[0].dimension,
        repeat=repeat,
        durability=str(getattr(store_params, "durability", "")),
        sparse_solver=solver_name(),
        ratio=statistics.median(r.ratio for r in runs),
        ratio_cpu=statistics.median(r.ratio_cpu for r in runs),
        ratio_with_final=statistics.median(r.ratio_with_final for r in runs),
        pipeline_fps=statistics.median(len(frames) / r.pipeline_s for r in runs),
        bare_fps=statistics.median(len(frames) / r.bare_s for r in runs),
        pipeline_cpu_s=statistics.median(r.pipeline_cpu_s for r in runs),
        bare_cpu_s=statistics.median(r.bare_cpu_s for r in runs),
        final_s=statistics.median(r.final_s for r in runs),
        latency=Latency(
            statistics.median(r.latency.p50_ms for r in runs),
            statistics.median(r.latency.p99_ms for r in runs),
            max(r.latency.max_ms for r in runs),
        ),
        bare_latency=Latency(
            statistics.median(r.bare_latency.p50_ms for r in runs),
            statistics.median(r.bare_latency.p99_ms for r in runs),
            max(r.bare_latency.max_ms for r in runs),
        ),
        roles=_median_roles(runs),
        peak_rss_mb=max(r.peak_rss_mb for r in runs),
        frames_rss_mb=runs[0].start_rss_mb,
        runs=runs,
        cpu_latency=_median_latency([r.cpu_latency for r in runs if r.cpu_latency is not None]),
        slowest_roles=_median_shares([slow_shares(r.slowest) for r in runs]),
    )


def _median_latency(latencies: list[Latency]) -> Latency | None:
    """Medians of p50 and p99, the largest max (None without latencies)."""
    if not latencies:
        return None
    return Latency(
        statistics.median(x.p50_ms for x in latencies),
        statistics.median(x.p99_ms for x in latencies),
        max(x.max_ms for x in latencies),
    )


def _median_shares(shares: list[dict[str, float]]) -> dict[str, float]:
    """Per role, the median of its shares over the runs (0 in a run without it)."""
    names = {name for run in shares for name in run}
    medians = {name: statistics.median(run.get(name, 0.0) for run in shares) for name in names}
    return dict(sorted(medians.items(), key=lambda item: -item[1]))


def _print_table(result: RunBench) -> None:
    from rich.console import Console
    from rich.table import Table

    console = Console()
    console.print(
        f"{result.data}: {result.frames} frames ({result.dimension}D), {result.repeat} runs, "
        f"checkpoints by {result.durability or '?'}, sparse solver {result.sparse_solver}",
        markup=False,
        highlight=False,
    )
    table = Table(title="whole pipeline vs bare KISS-ICP (medians of the runs)")
    table.add_column("figure")
    table.add_column("pipeline", justify="right")
    table.add_column("bare KISS-ICP", justify="right")
    table.add_row("frames per second", f"{result.pipeline_fps:.0f}", f"{result.bare_fps:.0f}")
    table.add_row("CPU seconds", f"{result.pipeline_cpu_s:.2f}", f"{result.bare_cpu_s:.2f}")
    for label, key in (("p50", "p50_ms"), ("p99", "p99_ms"), ("max", "max_ms")):
        table.add_row(
            f"frame latency {label} (ms)",
            f"{getattr(result.latency, key):.2f}",
            f"{getattr(result.bare_latency, key):.2f}",
        )
    if result.cpu_latency is not None:
        for label, key in (("p50", "p50_ms"), ("p99", "p99_ms"), ("max", "max_ms")):
            table.add_row(
                f"frame CPU time {label} (ms)", f"{getattr(result.cpu_latency, key):.2f}", ""
            )
    table.add_row("ratio (bare time / pipeline time)", f"{result.ratio:.3f}", "")
    table.add_row("ratio, CPU time", f"{result.ratio_cpu:.3f}", "")
    table.add_row(
        f"ratio with the end of the run ({result.final_s:.2f} s)",
        f"{result.ratio_with_final:.3f}",
        "",
    )
    table.add_row("peak RSS (MB)", f"{result.peak_rss_mb:.0f}", "")
    console.print(table)
    roles = Table(title="time per role during the frame loop (medians of the runs)")
    roles.add_column("role")
    roles.add_column("seconds", justify="right")
    roles.add_column("share", justify="right")
    roles.add_column("calls", justify="right")
    roles.add_column("most in a frame (ms)", justify="right")
    ordered = sorted(result.roles.items(), key=lambda item: -item[1].seconds)
    for name, role in ordered:
        most = f"{role.frame_max_ms:.1f}" if name != ENGINE else ""
        roles.add_row(name, f"{role.seconds:.3f}", f"{role.share:.1%}", str(role.calls), most)
    console.print(roles)
    if result.slowest_roles:
        shares = ", ".join(f"{name} {share:.0%}" for name, share in result.slowest_roles.items())
        console.print(f"slowest 1% of frames, time by role: {shares}", markup=False)


def register(bench_app: typer.Typer) -> None:
    """Add ``slamrt bench run``."""

    @bench_app.command("run")
    def run_command(
        data: Annotated[Path, typer.Argument(help="A log, bag or scan folder, as slamrt run.")],
        repeat: Annotated[
            int, typer.Option("--repeat", "--repeats", help="Lockstep runs (medians).")
        ] = 3,
        config: Annotated[
            Path | None, typer.Option("--config", help="A TOML config (default: the defaults).")
        ] = None,
        data_format: Annotated[
            str | None, typer.Option("--format", help="Reader name (default: sniffed).")
        ] = None,
        frames: Annotated[
            int | None, typer.Option("--frames", help="Bench the first N frames only.")
        ] = None,
        workdir: Annotated[
            Path | None,
            typer.Option("--workdir", help="Folder for the runs' outputs (default: temp)."),
        ] = None,
        durability: Annotated[
            str | None,
            typer.Option(
                "--durability", help="Checkpoints by 'rename' or 'fsync' (default: config's)."
            ),
        ] = None,
        as_json: Annotated[bool, typer.Option("--json", help="Print one JSON object.")] = False,
    ) -> None:
        """The whole pipeline vs bare KISS-ICP, same frames: ratio, latency, role times, memory."""
        result = bench_run(
            data,
            repeat=repeat,
            config=config,
            data_format=data_format,
            max_frames=frames,
            workdir=workdir,
            durability=durability,
        )
        if as_json:
            typer.echo(json.dumps(result.as_json()))
            return
        _print_table(result)
