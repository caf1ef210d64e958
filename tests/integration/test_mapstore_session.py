"""Multi-session through the run command: a saved atlas is loaded by ``Init`` and saved again."""

from __future__ import annotations

from pathlib import Path

from slamrt.cli import main
from slamrt.mapstore import load_atlas, save_atlas
from tests.unit.mapstore.test_mapstore import random_atlas


def _run(data: Path, out: Path, atlas: Path) -> int:
    """Run ``slamrt run`` and return its exit code."""
    try:
        main(["run", str(data), "-o", str(out), "--atlas", str(atlas), "-q", "--no-plot"])
    except SystemExit as done:
        return int(done.code or 0)
    return 0


def test_second_session_starts_from_the_saved_atlas(shared_data: Path, tmp_path: Path) -> None:
    log = shared_data / "intel" / "intel-corrected.log.gz"
    previous = random_atlas(5)
    save_atlas(previous, tmp_path / "before")
    assert _run(log, tmp_path / "run", tmp_path / "before") == 0
    after = load_atlas(tmp_path / "run" / "atlas")
    assert len(after.local_maps) >= len(previous.local_maps)
    # the new session maps in a map of its own (a later tracking loss may start more)
    new = sorted(set(after.map_ids()) - set(previous.map_ids()))
    assert new and new[0] == max(previous.map_ids()) + 1
    assert after.current_map >= new[0]
    assert (tmp_path / "run" / "map.ply").is_file()


def test_a_damaged_saved_atlas_stops_the_run(shared_data: Path, tmp_path: Path) -> None:
    save_atlas(random_atlas(3), tmp_path / "before")
    (tmp_path / "before" / "manifest.json").write_text("{")
    log = shared_data / "intel" / "intel-corrected.log.gz"
    assert _run(log, tmp_path / "run", tmp_path / "before") == 1
