"""``slamrt --help`` loads the CLI only: the libraries of the commands load when they run.

Structural checks in a fresh interpreter (``sys.modules``), never timings; and the command
groups, whose modules load on first use, still list every subcommand.
"""

from __future__ import annotations

import json
import subprocess
import sys

from typer.testing import CliRunner

from slamrt.cli import app

#: Libraries only commands need; none may load for ``import slamrt.cli`` or ``slamrt --help``.
HEAVY = (
    "scipy",
    "kiss_icp",
    "matplotlib",
    "map_closures",
    "rosbags",
    "numpy",
    "pydantic",
    "lxml",
    "statemachine",
    "slamrt.pipeline",
    "slamrt.session",
    "slamrt.chart",
    "slamrt.bench",
)


def _loaded_after(code: str) -> list[str]:
    """The HEAVY modules loaded in a fresh interpreter after running ``code``."""
    probe = (
        f"{code}\n"
        "import json, sys\n"
        f"print(json.dumps(sorted(m for m in {HEAVY!r} if m in sys.modules)))\n"
    )
    done = subprocess.run(
        [sys.executable, "-c", probe], capture_output=True, text=True, check=True, timeout=120
    )
    return json.loads(done.stdout.strip().splitlines()[-1])


def test_importing_the_cli_loads_no_command_library():
    assert _loaded_after("import slamrt.cli") == []


def test_help_loads_no_command_library():
    code = (
        "import contextlib, io\n"
        "from slamrt.cli import main\n"
        "with contextlib.redirect_stdout(io.StringIO()):\n"
        "    try:\n"
        "        main(['--help'])\n"
        "    except SystemExit as exc:\n"
        "        assert not exc.code, exc.code\n"
    )
    assert _loaded_after(code) == []


def test_groups_list_their_subcommands_when_run():
    groups = {
        "eval": ("ate", "rpe", "relations", "carmen-reference"),
        "map": ("info", "export"),
        "bench": ("engine", "optimizer", "tracker"),
        "experiment": ("case-study", "kidnap", "sweep"),
    }
    top = CliRunner().invoke(app, ["--help"])
    assert top.exit_code == 0
    for group, subcommands in groups.items():
        assert group in top.output
        result = CliRunner().invoke(app, [group, "--help"])
        assert result.exit_code == 0, result.output
        assert all(name in result.output for name in subcommands), (group, result.output)
