"""Charts: read, check and run SCXML statecharts with slamrt's bindings.

The only package that imports ``statemachine``. Typical use::

    from slamrt.chart import load_chart, default_bindings

    chart = load_chart("statecharts/slam.scxml", bindings=default_bindings())
    machine = chart.build(guard=flags.__getitem__, call=components.run, listener=trace)
    machine.send("measurement")
    machine.configuration        # frozenset of active state ids
"""

from slamrt.chart.bindings import Bindings, default_bindings
from slamrt.chart.diagnostics import Diagnostic
from slamrt.chart.loader import check_chart, load_chart
from slamrt.chart.machine import ChartMachine, Listener
from slamrt.chart.model import SCXML_NS, SLAM_NS, Chart

__all__ = [
    "SCXML_NS",
    "SLAM_NS",
    "Bindings",
    "Chart",
    "ChartMachine",
    "Diagnostic",
    "Listener",
    "check_chart",
    "default_bindings",
    "load_chart",
]
