"""``slamrt simulate``: write a scenario's sensor data as datasets that ``slamrt run`` reads.

Each session (power on to power off) becomes ``DIR/session-K/``, opened by the ``sim`` data
source; ground truth, step labels and world events go to separate files beside the data.
"""

from __future__ import annotations

import json
import time
from pathlib import Path
from typing import Annotated

import typer
from rich.console import Console

from slamrt.errors import ConfigError


def register(app: typer.Typer) -> None:
    """Add the ``simulate`` command."""

    @app.command("simulate")
    def simulate_command(
        scenario: Annotated[
            str, typer.Argument(help="A shipped scenario (case_study, kidnap) or a YAML path.")
        ],
        output: Annotated[Path, typer.Option("-o", "--output", help="Folder to write.")],
        seed: Annotated[
            int | None, typer.Option("--seed", help="Override the scenario's seed.")
        ] = None,
        sensor: Annotated[str, typer.Option("--sensor", help="laser2d or lidar3d.")] = "laser2d",
        randomize: Annotated[
            bool,
            typer.Option("--randomize", help="Randomize kidnap points, failures, noise, start."),
        ] = False,
        plot: Annotated[
            bool, typer.Option("--plot", help="Also draw DIR/world.png (world and true path).")
        ] = False,
        as_json: Annotated[bool, typer.Option("--json", help="Print a JSON summary.")] = False,
    ) -> None:
        """Simulate a scenario and write one dataset per session.

        Examples:

          slamrt simulate case_study -o sim/case

          slamrt run sim/case/session-0 -o out/case-0
        """
        from slamrt.sim.dataset import write_dataset
        from slamrt.sim.randomize import randomize as randomized
        from slamrt.sim.scenario import load_scenario

        if sensor not in ("laser2d", "lidar3d"):
            raise ConfigError(f"unknown sensor {sensor!r}: use laser2d or lidar3d")
        sc = load_scenario(scenario)
        if randomize:
            sc = randomized(sc, sc.seed if seed is None else seed)
        elif seed is not None:
            sc = sc.with_seed(seed)
        started = time.perf_counter()
        folders = write_dataset(sc, output, sensor, plot=plot)
        wall = time.perf_counter() - started
        index_path = output / "scenario.json"
        index = json.loads(index_path.read_text(encoding="utf-8"))
        index["randomized"] = randomize
        index_path.write_text(json.dumps(index, indent=1) + "\n", encoding="utf-8")
        if as_json:
            typer.echo(json.dumps({**index, "output": str(output), "seconds": round(wall, 3)}))
            return
        console = Console(highlight=False)
        console.print(
            f"{sc.name}: {sum(index['frames'])} {sensor} scans in {len(folders)} session(s), "
            f"{wall:.1f} s"
        )
        for folder, n in zip(folders, index["frames"], strict=True):
            console.print(f"  {folder}/  {n} scans  (run: slamrt run {folder})")
