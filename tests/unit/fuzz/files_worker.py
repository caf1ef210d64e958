"""Reads fuzzed data files one after the other, in its own process, under an address-space cap.

``python files_worker.py JOB.json``: ``JOB`` holds ``memory_mb`` (address space allowed on top
of what the process uses after its imports) and ``cases`` (``[{"id", "kind", "path"}]``, kind one
of ``ply``, ``pcd``, ``kitti``, ``g2o``, ``atlas``). For each case it prints ``{"start": id}``
before and ``{"id": id, "outcome": ...}`` after reading: ``ok``, ``error`` (a ``SlamrtError``,
with its message) or ``crash`` (any other exception, a ``MemoryError`` from the cap included,
with its traceback). A hang shows as a ``start`` without its outcome when the caller's timeout
ends the process.
"""

from __future__ import annotations

import json
import os
import resource
import sys
import traceback
from pathlib import Path
from typing import Any


def _emit(record: dict) -> None:
    sys.stdout.write(json.dumps(record) + "\n")
    sys.stdout.flush()


def _vm_bytes() -> int:
    for line in Path("/proc/self/status").read_text().splitlines():
        if line.startswith("VmSize:"):
            return int(line.split()[1]) * 1024
    return 0


def _read(kind: str, path: Path) -> Any:
    from slamrt.commands.map import atlas_info
    from slamrt.io.kitti import KittiFolder
    from slamrt.io.pointcloud_folder import PcdFolder, PlyFolder, read_pcd, read_ply
    from slamrt.posegraph.g2o import read_g2o

    if kind == "ply":
        list(PlyFolder(path))  # lenient: bad files are skipped
        return read_ply(path).shape
    if kind == "pcd":
        list(PcdFolder(path))
        return read_pcd(path).shape
    if kind == "kitti":
        return [m.points.shape for m in KittiFolder(path, {"strict": True})]
    if kind == "g2o":
        return len(read_g2o(path, repair_information=True).graph.edges)
    if kind == "atlas":
        return atlas_info(path)["nodes"]
    raise ValueError(kind)


def main(job_file: str) -> int:
    import numpy  # noqa: F401 - imported before the cap is set

    import slamrt.commands.map  # noqa: F401
    import slamrt.io.kitti  # noqa: F401
    import slamrt.io.pointcloud_folder  # noqa: F401
    import slamrt.posegraph.g2o  # noqa: F401
    from slamrt.errors import SlamrtError

    job = json.loads(Path(job_file).read_text(encoding="utf-8"))
    cap = _vm_bytes() + int(job["memory_mb"]) * 2**20
    resource.setrlimit(resource.RLIMIT_AS, (cap, cap))
    for case in job["cases"]:
        _emit({"start": case["id"]})
        try:
            _read(case["kind"], Path(case["path"]))
            _emit({"id": case["id"], "outcome": "ok"})
        except SlamrtError as exc:
            _emit({"id": case["id"], "outcome": "error", "message": str(exc)})
        except BaseException:  # noqa: BLE001 - reported to the test as a crash
            _emit({"id": case["id"], "outcome": "crash", "message": traceback.format_exc()})
    return 0


if __name__ == "__main__":
    os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
    raise SystemExit(main(sys.argv[1]))
