"""A sweep's output folder is held for the sweep: a second sweep into it is refused."""

from __future__ import annotations

from pathlib import Path

import pytest

from slamrt.cli import main
from slamrt.errors import ConfigError
from slamrt.experiments.sweep import LOCK_FILE, claim_output


def test_a_held_folder_is_refused_naming_the_holder(tmp_path: Path) -> None:
    held = claim_output(tmp_path / "sw")
    try:
        with pytest.raises(ConfigError, match=r"sweep still running \(pid \d+"):
            claim_output(tmp_path / "sw")
    finally:
        held.close()
    claim_output(tmp_path / "sw").close()  # free again once the first sweep let go
    assert (tmp_path / "sw" / LOCK_FILE).is_file()


def test_the_cli_refuses_a_second_sweep_into_one_folder(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "sw"
    held = claim_output(out)
    try:
        with pytest.raises(SystemExit) as exit_info:
            main(["experiment", "sweep", "--seeds", "1", "--charts", "ldso", "-o", str(out)])
    finally:
        held.close()
    assert exit_info.value.code == 1
    assert f"{out} is the output folder of a sweep still running" in capsys.readouterr().err
    assert not (out / "runs.jsonl").exists()  # nothing of the running sweep's was touched
