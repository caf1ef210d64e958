"""Charts: read, check and run SCXML statecharts with slamrt's bindings.

The only package that imports ``statemachine``. Typical use (the engine passes its
components' flags and operations; here a dict of flags and a list that records the calls)::

    from slamrt.chart import default_bindings, load_chart

    flags = dict.fromkeys(default_bindings().flags, False)
    calls: list[str] = []
    chart = load_chart("statecharts/slam.scxml", bindings=default_bindings())
    machine = chart.build(guard=flags.__getitem__, call=calls.append)
    machine.configuration        # frozenset({'Interruptible', 'Init'}): the active state ids
    flags["initialized"] = True
    machine.send("measurement")  # Init -> Idle; calls: map_store.load, tracker.reset, ...
"""

from slamrt.chart.bindings import Bindings, ChartBindings, default_bindings
from slamrt.chart.diagnostics import Diagnostic
from slamrt.chart.loader import check_chart, load_chart
from slamrt.chart.machine import ChartMachine, Listener
from slamrt.chart.model import SCXML_NS, SLAM_NS, Chart

__all__ = [
    "SCXML_NS",
    "SLAM_NS",
    "Bindings",
    "Chart",
    "ChartBindings",
    "ChartMachine",
    "Diagnostic",
    "Listener",
    "check_chart",
    "default_bindings",
    "load_chart",
]
