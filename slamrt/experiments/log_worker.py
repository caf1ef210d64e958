"""One log of the real-log benchmark, run in its own process (``python -m`` this module).

``python -m slamrt.experiments.log_worker LOG OUT`` runs ``LOG`` with the default
configuration into ``OUT`` (what ``slamrt run LOG -o OUT --no-plot`` writes), then writes
``OUT/benchmark/map_<id>.tum`` (each final map's trajectory, in that map's own frame) and
``OUT/benchmark/worker.json`` (frames, states, maps and their pose counts, the error if any).
Running each log in its own process lets the parent measure that log's CPU time and peak
memory alone, and keeps the other logs' rows when one run dies. Exit code 0 when the run ended
without error, 1 on a :class:`~slamrt.errors.SlamrtError` (its message in ``worker.json``).
"""

from __future__ import annotations

import json
import sys
from pathlib import Path
from typing import Any

from slamrt.errors import SlamrtError

#: Folder under a run's output that holds the benchmark's own files.
BENCH_DIR = "benchmark"


def run_log(log: Path, output: Path) -> dict[str, Any]:
    """Run ``log`` into ``output`` with the default configuration; the ``worker.json`` doc."""
    from slamrt.io.trajectory import write_tum
    from slamrt.pipeline import run

    bench = output / BENCH_DIR
    bench.mkdir(parents=True, exist_ok=True)
    doc: dict[str, Any] = {"log": str(log), "error": None, "maps": {}}
    try:
        result = run(log, output_dir=output, plot=False)
    except SlamrtError as exc:
        doc["error"] = str(exc)
        return doc
    doc.update(frames=result.frames, states=result.states, interrupted=result.interrupted)
    if result.error is not None:
        doc["error"] = str(result.error)
    atlas = result.atlas
    if atlas is not None:
        for map_id in atlas.map_ids():
            times, poses = atlas.trajectory_poses(map_id)
            write_tum(bench / f"map_{map_id}.tum", list(zip(times, poses, strict=True)))
            doc["maps"][str(map_id)] = len(times)
    return doc


def main(argv: list[str]) -> int:
    """Entry point: ``LOG OUT``; writes ``OUT/benchmark/worker.json``."""
    if len(argv) != 2:
        print("usage: python -m slamrt.experiments.log_worker LOG OUT", file=sys.stderr)
        return 2
    log, output = Path(argv[0]), Path(argv[1])
    doc = run_log(log, output)
    (output / BENCH_DIR / "worker.json").write_text(json.dumps(doc, indent=1), encoding="utf-8")
    return 1 if doc["error"] else 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
