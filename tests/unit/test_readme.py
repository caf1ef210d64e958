"""The README is the front door: its commands, links and headline figures must stay true."""

from __future__ import annotations

import re

import click
import typer
from typer.testing import CliRunner

from slamrt.cli import app
from tests.paths import PROJECT_ROOT

README = (PROJECT_ROOT / "README.md").read_text(encoding="utf-8")
RESULTS = (PROJECT_ROOT / "docs" / "results.md").read_text(encoding="utf-8")


def _section(text: str, heading: str) -> str:
    return text.split(f"\n## {heading}\n", 1)[1].split("\n## ", 1)[0]


def _bash_blocks(text: str) -> list[str]:
    return re.findall(r"```bash\n(.*?)```", text, re.DOTALL)


def _quickstart_commands() -> list[str]:
    block = _bash_blocks(_section(README, "Quickstart"))[0]
    return [line.strip() for line in block.splitlines() if line.strip() and line[0] != "#"]


def _slamrt_lines() -> list[str]:
    """Every ``slamrt ...`` command line of the README's bash blocks, comments cut off."""
    lines = []
    for block in _bash_blocks(README):
        for line in block.splitlines():
            command = line.split(" #", 1)[0].strip()
            if command.startswith("slamrt "):
                lines.append(command)
    return lines


def _resolve(words: list[str]) -> tuple[click.Command, list[str]]:
    """The click command a README line names (groups followed down), and its path."""
    command: click.Command = typer.main.get_command(app)
    path: list[str] = []
    for word in words:
        if not isinstance(command, click.Group) or not re.fullmatch(r"[a-z][a-z-]*", word):
            break
        sub = command.get_command(click.Context(command), word)
        assert sub is not None, f"slamrt {' '.join([*path, word])}: no such command"
        command, path = sub, [*path, word]
    return command, path


def test_ci_runs_exactly_the_readme_test_command():
    commands = _quickstart_commands()
    assert len(commands) == 2, commands
    assert commands[0].endswith("slamrt run"), commands[0]
    test_command = commands[1]
    assert test_command == 'pip install -e ".[test]" && python -m pytest'
    ci = (PROJECT_ROOT / ".ci" / "run").read_text(encoding="utf-8")
    assert test_command in ci.splitlines()


def test_the_command_list_names_the_main_commands():
    block = _bash_blocks(_section(README, "Commands"))[0]
    listed = {m.group(1) for m in re.finditer(r"^slamrt ([a-z-]+)", block, re.MULTILINE)}
    assert {"validate", "dry-run", "render", "plugins", "run", "eval", "optimize"} <= listed


def test_every_command_and_option_the_readme_shows_exists():
    lines = _slamrt_lines()
    assert len(lines) >= 20, lines
    runner = CliRunner()
    for line in lines:
        words = line.split()[1:]
        command, path = _resolve(words)
        assert path, line
        result = runner.invoke(app, [*path, "--help"])
        assert result.exit_code == 0, (line, result.output)
        known = {opt for param in command.params for opt in (*param.opts, *param.secondary_opts)}
        for word in words:
            if word.startswith("-"):
                assert word in known, f"{line}: {word} is not an option of slamrt {' '.join(path)}"


def _slug(heading: str) -> str:
    """The anchor GitHub gives a Markdown heading."""
    return re.sub(r"[^\w\- ]", "", heading.strip().lower()).replace(" ", "-")


def test_every_link_of_the_readme_resolves():
    anchors = {_slug(h) for h in re.findall(r"^#+ (.+)$", RESULTS, re.MULTILINE)}
    links = re.findall(r"\]\(([^)\s]+)\)", README)
    assert links
    for link in links:
        if link.startswith(("http://", "https://")):
            continue
        target, _, anchor = link.partition("#")
        assert (PROJECT_ROOT / target).exists(), f"README links to missing {target}"
        if anchor:
            assert target == "docs/results.md", link
            assert anchor in anchors, f"README links to no heading of docs/results.md: #{anchor}"


def test_the_readme_results_are_the_ones_docs_results_states():
    table = [row for row in _section(README, "Results").splitlines() if row.startswith("| ")]
    rows = table[2:]  # header and rule
    assert len(rows) >= 8, rows
    for row in rows:
        figure = row.split("|")[2]
        numbers = re.findall(r"\d+(?:\.\d+)?(?:/\d+|x)?", figure)
        assert numbers, row
        for number in numbers:
            assert number in RESULTS, f"{number} (README results: {row}) not in docs/results.md"


def test_the_readme_stays_a_front_door():
    assert len(README.encode("utf-8")) <= 15 * 1024
    for history in ("this release", "last release", "issue ", "session 1 ", "used to"):
        assert history not in README.lower(), history
