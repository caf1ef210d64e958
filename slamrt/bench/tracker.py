"""``slamrt bench tracker``: slamrt's tracking-and-mapping rate against a bare KISS-ICP loop.

For each sequence, the measurements are read once into memory; then, alternating (the first
of the two goes second on every other repeat), in the same run:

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

Each figure is the median over ``repeats`` runs; ``ratio`` = slamrt / bare (target >= 0.9).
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


def _slamrt_once(frames: list[Measurement], dimension: int) -> tuple[float, Any]:
    """Seconds for the engine to step through ``frames``; also returns the tracker."""
    config = parse_config(TRACKING_ONLY_TOML, path="<bench tracker>")
    context = SlamContext(atlas=Atlas(dimension=dimension), config=config)
    components = ComponentSet.from_config(config, context)
    chart = load_chart(config.chart_path(), bindings=components.bindings())
    engine = Engine(chart, components, context, trace=Trace(keep=False))
    engine.start()
    start = time.perf_counter()
    for m in frames:
        engine.step(m)
    return time.perf_counter() - start, components.component("tracker")


def _bare_once(frames: list[Measurement], kiss_config: Any) -> float:
    """Seconds for a bare ``KissICP.register_frame`` loop over the same frames."""
    odometry = KissICP(kiss_config)
    empty = np.zeros(0)
    start = time.perf_counter()
    for m in frames:
        if m.odometry is not None:
            odometry.last_delta = m.odometry
        odometry.register_frame(m.points, empty)
    return time.perf_counter() - start


def bench_sequence(name: str, frames: list[Measurement], repeats: int) -> dict[str, Any]:
    """Median fps of slamrt and of bare KISS-ICP on ``frames`` (alternating runs)."""
    if not frames:
        raise SlamrtError(f"bench tracker: sequence {name!r} has no frames")
    dimension = frames[0].dimension
    ours, bare = [], []
    config = None
    for k in range(repeats):
        if k % 2 and config is not None:  # every other repeat the bare loop goes first
            bare.append(len(frames) / _bare_once(frames, config))
            ours.append(len(frames) / _slamrt_once(frames, dimension)[0])
            continue
        seconds, tracker = _slamrt_once(frames, dimension)
        config = tracker.config
        ours.append(len(frames) / seconds)
        bare.append(len(frames) / _bare_once(frames, config))
    slamrt_fps, bare_fps = statistics.median(ours), statistics.median(bare)
    return {
        "frames": len(frames),
        "slamrt_fps": slamrt_fps,
        "bare_fps": bare_fps,
        "ratio": slamrt_fps / bare_fps,
        "runs_slamrt_fps": ours,
        "runs_bare_fps": bare,
    }


def run_bench(intel: Path | None, frames_3d: int, repeats: int) -> dict[str, Any]:
    """Bench every available sequence; ``ratio`` is the lowest ratio over them."""
    sequences: dict[str, list[Measurement]] = {}
    if intel is not None and intel.is_file():
        sequences["intel"] = list(open_source(intel))
    with tempfile.TemporaryDirectory() as tmp:
        generate_sequence(tmp, frames=frames_3d, seed=0)
        sequences["synthetic_3d"] = list(open_source(tmp, "kitti"))
    results = {name: bench_sequence(name, f, repeats) for name, f in sequences.items()}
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
    ) -> None:
        """Frames per second of slamrt's tracking and mapping vs bare KISS-ICP, same frames."""
        result = run_bench(intel or DEFAULT_INTEL, frames_3d, repeats)
        if as_json:
            typer.echo(json.dumps(result))
            return
        for name, r in result["sequences"].items():
            typer.echo(
                f"{name}: {r['frames']} frames, slamrt {r['slamrt_fps']:.0f} fps, "
                f"bare KISS-ICP {r['bare_fps']:.0f} fps, ratio {r['ratio']:.2f}"
            )
        typer.echo(f"lowest ratio: {result['ratio']:.2f} (target >= 0.9)")
