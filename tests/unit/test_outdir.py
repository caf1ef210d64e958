"""The output folder of a run: created with a clear error, held by one run at a time, freed
when the run ends or its process dies."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

from slamrt.errors import SlamrtError
from slamrt.outdir import LOCK_FILE, claim_output


def test_a_held_folder_is_refused_naming_the_holder(tmp_path: Path) -> None:
    lock = claim_output(tmp_path / "out")
    assert (tmp_path / "out" / LOCK_FILE).read_text().strip().isdigit()
    with pytest.raises(SlamrtError, match=r"out: the output folder is in use by another run \(pid"):
        claim_output(tmp_path / "out")
    lock.release()
    lock.release()  # twice is harmless
    claim_output(tmp_path / "out").release()


def test_a_killed_holder_does_not_block_the_next_run(tmp_path: Path) -> None:
    holder = subprocess.Popen(
        [sys.executable, "-c",
         "import sys, time; from slamrt.outdir import claim_output; "
         f"lock = claim_output({str(tmp_path / 'out')!r}); print('held', flush=True); "
         "time.sleep(60)"],
        stdout=subprocess.PIPE, text=True,
    )  # fmt: skip
    try:
        assert holder.stdout is not None and holder.stdout.readline().strip() == "held"
        with pytest.raises(SlamrtError, match=f"pid {holder.pid}"):
            claim_output(tmp_path / "out")
    finally:
        holder.kill()
        holder.wait()
    claim_output(tmp_path / "out").release()  # the lock file stays, the lock is gone


def test_an_output_folder_that_cannot_be_made_is_an_error(tmp_path: Path) -> None:
    (tmp_path / "file").write_text("x")
    with pytest.raises(SlamrtError, match=r"file: cannot use as output folder: a file"):
        claim_output(tmp_path / "file")
    with pytest.raises(SlamrtError, match=r"cannot create the output folder: Not a directory"):
        claim_output(tmp_path / "file" / "sub")
