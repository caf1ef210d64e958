"""``slamrt bench tracker``: slamrt's tracking-and-mapping rate against a bare KISS-ICP loop.

For each sequence, the measurements are read once into memory; then, in each of ``repeats``
runs, both loops step through the frames in lockstep, each frame first into one and then into
the other (the order alternates from frame to frame), each timed on its own: a busy machine
slows both alike, which two whole-sequence runs one after the other do not ensure. Per run:

- ``slamrt_fps``: the engine with the default chart and the default components of tracking and
  mapping (preprocessor, initializer, checked KISS-ICP tracker, local-map merger, map store
  without saving, global optimizer, map repair) steps through every frame, as ``slamrt run``
  does minus reading the data and writing the outputs. Loop closing and relocalization (the
  ``loop_detector``, ``loop_validator`` and ``relocalizer`` roles) are switched off
  (``fake``): this figure is the cost of tracking and mapping only; ``slamrt run`` with the
  default config closes loops on top of it (its ``summary.json`` gives the time per
  component);
- ``bare_fps``: ``KissICP.register_frame`` on the same points with the same KISS-ICP config the
  tracker built, and the same odometry prior (``last_delta``), nothing else.

Each fps is the median over the runs; ``ratio`` is the median over the runs of each run's
slamrt fps / bare fps (target >= 0.9).

With ``--breakdown`` the same lockstep also runs with parts of the tracker switched off, to
show what the ratio is made of: ``checks_off`` (``[components.tracker.checks] enabled =
false``: KISS-ICP's registration taken as it is), and in 2D ``refine_off`` (no point-to-line
refinement) and ``checks_refine_off`` (neither). ``check_cost`` is ``1 - ratio /
checks_off ratio``: the share of the frame rate the checks take (target: at most 0.2).
Sequences: the real Intel log (when ``../shared/data`` is beside the project, or given with
``--intel``) and a generated 3D LiDAR lap (``slamrt.io.lidar3d``).
"""

from __future__ import annotations

import json
import statistics
import tempfile
import time
from pathlib import Path
from typing import Annotated, Any

import numpy as np
import typer
from kiss_icp.kiss_icp import KissICP

from slamrt.atlas import Atlas
from slamrt.chart import load_chart
from slamrt.components.componentset import ComponentSet
from slamrt.components.context import SlamContext
from slamrt.config import TRACKING_ONLY_TOML, parse_config
from slamrt.engine.engine import Engine
from slamrt.engine.trace import Trace
from slamrt.errors import SlamrtError
from slamrt.io.lidar3d import generate_sequence
from slamrt.io.sources import open_source
from slamrt.measurement import Measurement

DEFAULT_INTEL = (
    Path(__file__).resolve().parents[2] / ".." / "shared" / "data" / "intel"
).resolve() / "intel-corrected.log.gz"


def _engine(config: Any, dimension: int) -> tuple[Engine, Any]:
    """A started engine with the tracking-only components; also returns the component set."""
    context = SlamContext(atlas=Atlas(dimension=dimension), config=config)
    components = ComponentSet.from_config(config, context)
    chart = load_chart(config.chart_path(), bindings=components.bindings())
    engine = Engine(chart, components, context, trace=Trace(keep=False))
    engine.start()
    return engine, components


# --breakdown: TOML added to the tracking-only config; the 2D-only ones switch off line_refine
# (keys of the [components.tracker] table, which names kiss_icp: the bench measures that tracker)
_TRACKER = '[components.tracker]\nplugin = "kiss_icp"\n'
_CHECKS_OFF = "checks.enabled = false\n"
_REFINE_OFF = "line_refine = false\n"
VARIANTS: dict[str, tuple[str, bool]] = {
    "checks_off": (_CHECKS_OFF, False),
    "refine_off": (_REFINE_OFF, True),
    "checks_refine_off": (_REFINE_OFF + _CHECKS_OFF, True),
}


def lockstep_once(
    frames: list[Measurement], dimension: int, extra_toml: str = ""
) -> tuple[float, float]:
    """Seconds of slamrt's engine and of a bare ``KissICP.register_frame`` loop on ``frames``,
    stepped frame by frame in lockstep (see the module docstring).

    The bare loop gets the same points, the KISS-ICP config the tracker builds
    (``KissIcpTracker.kiss_config``) and the same odometry prior (``last_delta``).
    ``extra_toml`` is appended to the tracking-only config (``--breakdown``'s variants).
    """
    text = TRACKING_ONLY_TOML + "\n" + _TRACKER + extra_toml
    config = parse_config(text, path="<bench tracker>")
    engine, components = _engine(config, dimension)
    timer = time.perf_counter
    empty = np.zeros(0)
    odometry = KissICP(components.component("tracker").kiss_config(dimension))
    ours = bare = 0.0
    for k, m in enumerate(frames):
        if k % 2:
            start = timer()
            if m.odometry is not None:
                odometry.last_delta = m.odometry
            odometry.register_frame(m.points, empty)
            bare += timer() - start
        start = timer()
        engine.step(m)
        ours += timer() - start
        if not k % 2:
            start = timer()
            if m.odometry is not None:
                odometry.last_delta = m.odometry
            odometry.register_frame(m.points, empty)
            bare += timer() - start
    return ours, bare


def bench_sequence(
    name: str, frames: list[Measurement], repeats: int, breakdown: bool = False
) -> dict[str, Any]:
    """Median fps of slamrt and of bare KISS-ICP on ``frames`` and the median ratio; with
    ``breakdown``, the same for each variant of :data:`VARIANTS` and the checks' cost."""
    if not frames:
        raise SlamrtError(f"bench tracker: sequence {name!r} has no frames")
    dimension = frames[0].dimension
    result = _bench_variant(frames, dimension, repeats, "")
    if breakdown:
        variants = {
            key: _bench_variant(frames, dimension, repeats, toml)
            for key, (toml, planar_only) in VARIANTS.items()
            if dimension == 2 or not planar_only
        }
        result["variants"] = variants
        result["check_cost"] = 1.0 - result["ratio"] / variants["checks_off"]["ratio"]
    return result


def _bench_variant(
    frames: list[Measurement], dimension: int, repeats: int, extra_toml: str
) -> dict[str, Any]:
    ours, bare, ratios = [], [], []
    for _ in range(repeats):
        seconds, bare_seconds = lockstep_once(frames, dimension, extra_toml)
        ours.append(len(frames) / seconds)
        bare.append(len(frames) / bare_seconds)
        ratios.append(bare_seconds / seconds)
    return {
        "frames": len(frames),
        "slamrt_fps": statistics.median(ours),
        "bare_fps": statistics.median(bare),
        "ratio": statistics.median(ratios),
        "runs_slamrt_fps": ours,
        "runs_bare_fps": bare,
        "runs_ratio": ratios,
    }


def run_bench(
    intel: Path | None, frames_3d: int, repeats: int, breakdown: bool = False
) -> dict[str, Any]:
    """Bench every available sequence; ``ratio`` is the lowest ratio over them."""
    sequences: dict[str, list[Measurement]] = {}
    if intel is not None and intel.is_file():
        sequences["intel"] = list(open_source(intel))
    with tempfile.TemporaryDirectory() as tmp:
        generate_sequence(tmp, frames=frames_3d, seed=0)
        sequences["synthetic_3d"] = list(open_source(tmp, "kitti"))
    results = {name: bench_sequence(name, f, repeats, breakdown) for name, f in sequences.items()}
    return {
        "ratio": min(r["ratio"] for r in results.values()),
        "repeats": repeats,
        "sequences": results,
    }


def register(bench_app: typer.Typer) -> None:
    """Add ``slamrt bench tracker``."""

    @bench_app.command("tracker")
    def tracker_command(
        intel: Annotated[
            Path | None, typer.Option("--intel", help="Intel CARMEN log (default: ../shared).")
        ] = None,
        frames_3d: Annotated[int, typer.Option("--frames-3d", help="3D frames.")] = 200,
        repeats: Annotated[int, typer.Option("--repeats", help="Runs per figure.")] = 3,
        as_json: Annotated[bool, typer.Option("--json", help="Print one JSON object.")] = False,
        breakdown: Annotated[
            bool,
            typer.Option(
                "--breakdown", help="Also with the checks (and 2D refinement) off: their cost."
            ),
        ] = False,
    ) -> None:
        """Frames per second of slamrt's tracking and mapping vs bare KISS-ICP, same frames."""
        result = run_bench(intel or DEFAULT_INTEL, frames_3d, repeats, breakdown)
        if as_json:
            typer.echo(json.dumps(result))
            return
        for name, r in result["sequences"].items():
            typer.echo(
                f"{name}: {r['frames']} frames, slamrt {r['slamrt_fps']:.0f} fps, "
                f"bare KISS-ICP {r['bare_fps']:.0f} fps, ratio {r['ratio']:.2f}"
            )
            for key, v in r.get("variants", {}).items():
                typer.echo(f"  {key}: ratio {v['ratio']:.2f}")
            if "check_cost" in r:
                typer.echo(f"  checks cost {r['check_cost']:.0%} of the frame rate (target <= 20%)")
        typer.echo(f"lowest ratio: {result['ratio']:.2f} (target >= 0.9)")
