"""The README is the front door: its set-up commands and command list must stay true."""

from __future__ import annotations

import re

from typer.testing import CliRunner

from slamrt.cli import app
from tests.paths import PROJECT_ROOT

PROJECT_ROOT = PROJECT_ROOT
README = (PROJECT_ROOT / "README.md").read_text(encoding="utf-8")


def _quickstart_commands() -> list[str]:
    block = README.split("## Quickstart", 1)[1].split("```bash", 1)[1].split("```", 1)[0]
    return [line.strip() for line in block.splitlines() if line.strip() and line[0] != "#"]


def test_ci_runs_exactly_the_readme_test_command():
    commands = _quickstart_commands()
    assert len(commands) == 2, commands
    test_command = commands[1]
    assert "pytest" in test_command
    ci = (PROJECT_ROOT / ".ci" / "run").read_text(encoding="utf-8")
    assert test_command in ci.splitlines()


def test_every_command_the_readme_lists_exists():
    block = README.split("## Commands", 1)[1].split("```bash", 1)[1].split("```", 1)[0]
    listed = {m.group(1) for m in re.finditer(r"^slamrt ([a-z-]+)", block, re.MULTILINE)}
    assert {"validate", "dry-run", "render", "plugins", "run", "eval", "optimize"} <= listed
    for name in sorted(listed):
        result = CliRunner().invoke(app, [name, "--help"])
        assert result.exit_code == 0, (name, result.output)
