"""``slamrt optimize``: optimize a g2o pose graph and write the result as g2o.

``--json`` prints strict JSON: a chi2 that is not finite is ``null``, with a ``notes`` entry.
"""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer
from rich.console import Console

from slamrt.commands import jsonout


def register(app: typer.Typer) -> None:
    """Add the ``optimize`` command to ``app``."""

    @app.command("optimize")
    def optimize_command(
        graph_file: Annotated[Path, typer.Argument(help="Input pose graph (.g2o).")],
        output: Annotated[Path, typer.Option("-o", "--output", help="Where to write the result.")],
        kernel: Annotated[
            str, typer.Option(help="Robust kernel on loop edges: none|huber|dcs.")
        ] = "none",
        kernel_parameter: Annotated[
            float | None, typer.Option(help="Huber threshold (default 1.345) or DCS phi (10).")
        ] = None,
        init: Annotated[str, typer.Option(help="Start: file|odometry|chordal.")] = "file",
        method: Annotated[str, typer.Option(help="lm (Levenberg-Marquardt) or gn.")] = "lm",
        max_iterations: Annotated[int, typer.Option(help="Iteration limit.")] = 100,
        repair_information: Annotated[
            bool,
            typer.Option(help="Replace non-positive-definite information instead of failing."),
        ] = False,
        as_json: Annotated[bool, typer.Option("--json", help="Print a JSON summary.")] = False,
    ) -> None:
        """Optimize a pose graph; chi2 is in gtsam's convention (Lie log error).

        Examples:

          slamrt optimize intel.g2o -o intel-opt.g2o

          slamrt optimize torus3D.g2o -o out.g2o --init chordal --json

          slamrt optimize noisy.g2o -o out.g2o --kernel dcs --kernel-parameter 10
        """
        from slamrt.posegraph.g2o import read_g2o, write_g2o
        from slamrt.posegraph.optimize import Settings
        from slamrt.posegraph.optimize import optimize as run_optimize

        data = read_g2o(graph_file, repair_information=repair_information)
        result = run_optimize(
            data.graph,
            method=method,
            kernel=kernel,
            kernel_parameter=kernel_parameter,
            init=init,
            settings=Settings(max_iterations=max_iterations),
        )
        write_g2o(data.graph, output)
        warnings = data.warnings + result.warnings
        if not result.converged:
            warnings.append(f"not converged: {result.message}")
        if as_json:
            summary = {
                "initial_chi2": result.initial_chi2,
                "final_chi2": result.final_chi2,
                "iterations": result.iterations,
                "time_s": result.time_s,
                "converged": result.converged,
                "nodes": len(data.graph.nodes),
                "edges": len(data.graph.edges),
                "warnings": warnings,
                "input_chi2": result.input_chi2,
                "final_cost": result.final_cost,
                "message": result.message,
                "method": result.method,
                "kernel": result.kernel,
                "init": result.init,
                "solver": result.solver,
                "output": str(output),
            }
            typer.echo(jsonout.dumps(summary))
            return
        console = Console(highlight=False)
        err = Console(stderr=True, highlight=False)
        for w in warnings:
            err.print(f"warning: {w}", markup=False)
        console.print(
            f"{graph_file.name}: {len(data.graph.nodes)} nodes, {len(data.graph.edges)} edges; "
            f"init {result.init}, {result.method}, kernel {result.kernel}",
            markup=False,
        )
        console.print(
            f"chi2 {result.initial_chi2:.6g} -> {result.final_chi2:.6g} in "
            f"{result.iterations} iterations, {result.time_s:.3f} s ({result.message})",
            markup=False,
        )
        console.print(f"wrote {output}", markup=False)
