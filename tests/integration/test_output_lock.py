"""A session holds its output folder (``-o``) from open to close; a failed open frees it.

Whole (short, simulated) runs: these take seconds, so they live with the integration tests.
"""

from __future__ import annotations

from pathlib import Path

import pytest

from slamrt.errors import SlamrtError
from slamrt.outdir import claim_output
from slamrt.session import Session
from slamrt.sim.dataset import write_dataset
from slamrt.sim.scenario import load_scenario
from tests.unit.test_run_paths import SCENARIO, WORLD


def test_a_session_holds_its_folder_until_it_closes(tmp_path: Path) -> None:
    (tmp_path / "w.yaml").write_text(WORLD, encoding="utf-8")
    (tmp_path / "s.yaml").write_text(SCENARIO, encoding="utf-8")
    data = write_dataset(load_scenario(tmp_path / "s.yaml"), tmp_path / "d", "laser2d")[0]
    session = Session.open(data, output_dir=tmp_path / "out")
    with pytest.raises(SlamrtError, match="in use by another run"):
        Session.open(data, output_dir=tmp_path / "out")
    session.run(3)
    session.close()
    with pytest.raises(SlamrtError, match="no such file"):  # a failed open frees it too
        Session.open(tmp_path / "missing.log", output_dir=tmp_path / "out")
    claim_output(tmp_path / "out").release()


def test_a_full_disk_names_the_file_and_the_atlas_checkpoint_that_loads(tmp_path: Path) -> None:
    import subprocess
    import sys

    (tmp_path / "w.yaml").write_text(WORLD, encoding="utf-8")
    (tmp_path / "s.yaml").write_text(SCENARIO, encoding="utf-8")
    data = write_dataset(load_scenario(tmp_path / "s.yaml"), tmp_path / "d", "laser2d")[0]
    limit = (  # files over 30 kB fail with EFBIG (as a full disk would with ENOSPC)
        "import resource, sys; resource.setrlimit(resource.RLIMIT_FSIZE, (30000, 30000)); "
        "from slamrt.cli import main; main(sys.argv[1:])"
    )
    out = tmp_path / "out"
    done = subprocess.run(
        [sys.executable, "-c", limit, "run", str(data), "-o", str(out), "-q", "--no-plot"],
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert done.returncode == 1, done.stderr
    assert "internal error" not in done.stderr
    assert f"{out / 'trace.jsonl'}: cannot write the trace: File too large" in done.stderr
    assert f"the atlas in {out / 'atlas'} keeps checkpoint gen-000001, which loads" in done.stderr
    from slamrt.mapstore import load_atlas

    assert load_atlas(out / "atlas").counts()["nodes"] >= 1
