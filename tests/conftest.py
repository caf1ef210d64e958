"""Shared test fixtures: where the real datasets are, and a skip when they are absent."""

from __future__ import annotations

from pathlib import Path

import pytest

PROJECT_ROOT = Path(__file__).resolve().parents[1]
SHARED_DATA = (PROJECT_ROOT / ".." / "shared" / "data").resolve()


@pytest.fixture(scope="session")
def shared_data() -> Path:
    """The folder of real datasets beside the project; skips the test when it is absent."""
    if not SHARED_DATA.is_dir():
        pytest.skip(
            "../shared/data not found: real-data tests need the shared datasets beside the project"
        )
    return SHARED_DATA


@pytest.fixture(scope="session")
def intel_default_run(shared_data: Path, tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The Intel log run once with the default configuration (what ``slamrt run LOG`` does),
    shared by the tests that score it or compare with it; skips when the log is absent."""
    from slamrt.cli import main

    log = shared_data / "intel" / "intel-corrected.log.gz"
    if not log.is_file():
        pytest.skip(f"{log} not found")
    out = tmp_path_factory.mktemp("intel-default")
    try:
        main(["run", str(log), "-o", str(out), "-q", "--no-plot"])
    except SystemExit as exc:
        assert not exc.code, f"slamrt run {log} exited with {exc.code}"
    return out
