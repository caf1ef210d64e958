"""``slamrt map``: inspect and export a saved atlas (a map-store folder).

``slamrt map info DIR`` verifies the whole store (every file against its sha256) and prints
what it holds: maps, local maps, nodes, edges by kind, closures, pools, trajectory samples,
dimension and format version. ``slamrt map export DIR -o OUT`` writes the map outputs of a run
(PLY, occupancy grid, g2o, trajectories, summary, plot) from it, e.g. from the last checkpoint
of a run that was killed. A store that cannot be loaded is an error (exit 1).
The group is declared in :mod:`slamrt.cli`; this module is imported only when it runs.
"""

from __future__ import annotations

from pathlib import Path
from typing import Annotated, Any

import typer
from rich.console import Console
from rich.table import Table

from slamrt.commands import jsonout
from slamrt.engine.trace import read_trace
from slamrt.io.writers import write_results
from slamrt.mapstore import MapStore

#: The subcommands of ``slamrt map`` (the group is declared in :mod:`slamrt.cli`).
map_app = typer.Typer()

AtlasDir = Annotated[Path, typer.Argument(help="Folder of a saved atlas (holds manifest.json).")]
AsJson = Annotated[bool, typer.Option("--json", help="Print one JSON object.")]


def atlas_info(folder: Path) -> dict[str, Any]:
    """What the atlas saved in ``folder`` holds, after a full verified load.

    Raises:
        MapStoreError: the store is missing, damaged or of a newer format.
    """
    store = MapStore(folder)
    atlas = store.load()
    manifest = store.manifest()
    per_map = {
        str(m): {
            "local_maps": len(atlas.local_maps_of(m)),
            "nodes": sum(1 for n in atlas.graph.nodes.values() if n.map_id == m),
            "points": int(sum(len(lm.points) for lm in atlas.local_maps_of(m))),
        }
        for m in atlas.map_ids()
    }
    pools = {
        str(pool): {"edges": len(edges), "kinds": sorted({str(e.kind) for e in edges})}
        for pool, edges in sorted(atlas.graph.pools().items())
    }
    return {
        "folder": str(store.folder),
        "format": manifest["format"],
        "format_version": manifest["format_version"],
        "generation": manifest.get("generation"),
        "saved_at": manifest.get("saved_at"),
        "dimension": atlas.dimension,
        "sensor": atlas.sensor,
        "current_map": atlas.current_map,
        **atlas.counts(),
        "per_map": per_map,
        "per_pool": pools,
        "stored_files": sorted(k for k in manifest["files"] if k in ("config", "trace")),
    }


def _table(info: dict[str, Any]) -> Table:
    table = Table(title=f"atlas {info['folder']}", show_header=False, title_justify="left")
    table.add_column("what", style="bold")
    table.add_column("value")
    kinds = ", ".join(f"{k} {n}" for k, n in info["edges_by_kind"].items())
    rows = [
        ("format", f"{info['format']} version {info['format_version']}"),
        ("saved", f"{info['saved_at']} (checkpoint {info['generation']})"),
        (
            "dimension",
            f"{info['dimension']}D" + (f", sensor {info['sensor']}" if info["sensor"] else ""),
        ),
        ("maps", f"{info['maps']} (current: {info['current_map']})"),
        ("local maps", str(info["local_maps"])),
        ("nodes", str(info["nodes"])),
        ("edges", f"{info['edges']} ({kinds})"),
        ("closures", str(info["closures"])),
        ("pools", str(info["pools"])),
        ("trajectory samples", str(info["trajectory"])),
        ("map points", str(info["points"])),
        ("also stored", ", ".join(info["stored_files"]) or "-"),
    ]
    for name, value in rows:
        table.add_row(name, value)
    for map_id, m in info["per_map"].items():
        table.add_row(
            f"  map {map_id}",
            f"{m['local_maps']} local maps, {m['nodes']} nodes, {m['points']} points",
        )
    return table


@map_app.command("info")
def info_command(folder: AtlasDir, as_json: AsJson = False) -> None:
    """Verify a saved atlas and show what it holds."""
    info = atlas_info(folder)
    if as_json:
        typer.echo(jsonout.dumps(info))
    else:
        Console(highlight=False).print(_table(info))


@map_app.command("export")
def export_command(
    folder: AtlasDir,
    output: Annotated[Path, typer.Option("-o", "--output", help="Folder to write into.")],
    resolution: Annotated[
        float, typer.Option("--resolution", min=0.001, help="Occupancy grid cell size (m).")
    ] = 0.05,
    no_plot: Annotated[bool, typer.Option("--no-plot", help="Do not draw map.png.")] = False,
) -> None:
    """Write map.ply, map.pgm/.yaml (2D), graph.g2o, trajectories, summary and map.png."""
    store = MapStore(folder)
    atlas = store.load()
    trace_text = store.read_text("trace")
    trace = read_trace(trace_text.splitlines()) if trace_text else None
    written = write_results(output, atlas, trace=trace, resolution=resolution, plot=not no_plot)
    Console(stderr=True, highlight=False).print(
        f"wrote {', '.join(sorted(written))} in {output}/", markup=False
    )
