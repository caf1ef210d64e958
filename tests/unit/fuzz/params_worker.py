"""Runs short sessions with given configs, one after the other, in its own process.

``python params_worker.py JOB.json``: ``JOB`` holds ``data`` (a session folder), ``out`` (a
folder for the runs' outputs), ``frames`` (measurements per run, 0: all) and ``cases``
(``[{"id": ..., "toml": ...}]``). For each case it prints ``{"start": id}`` before and
``{"id": id, "outcome": ...}`` after the run: ``ran`` (with the frame count), ``error`` (a
``SlamrtError``: a clear refusal) or ``crash`` (any other exception, with its traceback). A native
abort ends the process: the caller sees the last ``start`` without its outcome.
"""

from __future__ import annotations

import json
import sys
import traceback
from pathlib import Path


def _emit(record: dict) -> None:
    sys.stdout.write(json.dumps(record) + "\n")
    sys.stdout.flush()


def main(job_file: str) -> int:
    from slamrt.config import parse_config
    from slamrt.errors import SlamrtError
    from slamrt.session import Session

    job = json.loads(Path(job_file).read_text(encoding="utf-8"))
    out = Path(job["out"])
    for index, case in enumerate(job["cases"]):
        _emit({"start": case["id"]})
        try:
            config = parse_config(case["toml"], path="case.toml")
            with Session.open(job["data"], output_dir=out / f"case-{index}", config=config) as run:
                run.run(frames=job["frames"] or None)
                frames = run.frames
            failure = run.failure
            if failure is not None:
                _emit({"id": case["id"], "outcome": "error", "message": str(failure)})
            else:
                _emit({"id": case["id"], "outcome": "ran", "frames": frames})
        except SlamrtError as exc:
            _emit({"id": case["id"], "outcome": "error", "message": str(exc)})
        except Exception:  # noqa: BLE001 - reported to the test as a crash
            _emit({"id": case["id"], "outcome": "crash", "message": traceback.format_exc()})
    return 0


if __name__ == "__main__":
    raise SystemExit(main(sys.argv[1]))
