"""Diagrams of a chart: Graphviz DOT and Mermaid text, written from the Chart data.

python-statemachine's own ``contrib.diagram`` draws nested and parallel states too
(:func:`engine_dot`, :func:`engine_mermaid`), but it shows only the event and guard on edges
and title-cases ids (``Mappingregion``); our charts keep their do-activities on targetless
transitions, so the default drawing (:func:`to_dot`, :func:`to_mermaid`) labels every edge
with its actions and keeps ids exactly as in the file.

Compound and parallel states are drawn as clusters (parallel ones dashed, one sub-cluster per
region), final states with a double border, the default entry of every compound state as a small
black dot. Edges are labelled ``event [guard] / actions``. A transition leaving a compound
state starts at the cluster's border (Graphviz ``ltail``), using an invisible anchor node.
"""

from __future__ import annotations

import importlib.util

from slamrt.chart.model import Call, Chart, Raise, Send, StateNode, Transition
from slamrt.errors import ChartError


def _quote(text: str) -> str:
    escaped = text.replace("\\", "\\\\").replace('"', '\\"').replace("\n", "\\n")
    return f'"{escaped}"'


def edge_label(t: Transition) -> str:
    """``event [guard] / action, action`` (parts left out when absent)."""
    parts = []
    if t.event:
        parts.append(t.event)
    if t.cond:
        parts.append(f"[{' '.join(t.cond.split())}]")
    names = []
    for action in t.actions:
        if isinstance(action, Call):
            names.append(action.op)
        elif isinstance(action, Raise | Send):
            names.append(f"^{action.event}")
    if names:
        parts.append("/ " + ", ".join(names))
    return " ".join(parts)


def _state_label(node: StateNode) -> str:
    lines = [node.id]
    for word, blocks in (("entry", node.onentry), ("exit", node.onexit)):
        ops = [a.op for b in blocks for a in b if isinstance(a, Call)]
        if ops:
            lines.append(f"{word} / {', '.join(ops)}")
    return "\n".join(lines)


class _Dot:
    def __init__(self, chart: Chart) -> None:
        self.chart = chart
        self.lines: list[str] = []
        self._inits = 0

    def anchor(self, state_id: str) -> str:
        node = self.chart.states[state_id]
        return f"{state_id}__anchor" if node.children else state_id

    def render(self) -> str:
        name = self.chart.name or "chart"
        self.lines += [
            f"digraph {_quote(name)} {{",
            "  compound=true;",
            "  rankdir=TB;",
            '  node [shape=box, style="rounded", fontname="Helvetica"];',
            '  edge [fontname="Helvetica", fontsize=10];',
        ]
        self._entry(None, self.chart.initial, "  ")
        for state_id in self.chart.top:
            self._state(state_id, "  ")
        for t in self.chart.transitions:
            self._edge(t)
        self.lines.append("}")
        return "\n".join(self.lines) + "\n"

    def _entry(self, parent: str | None, targets: tuple[str, ...], pad: str) -> None:
        for target in targets:
            self._inits += 1
            dot = f"__initial{self._inits}"
            self.lines.append(f'{pad}{dot} [shape=point, width=0.15, label=""];')
            attrs = f" [lhead=cluster_{target}]" if self.chart.states[target].children else ""
            self.lines.append(f"{pad}{dot} -> {_quote(self.anchor(target))}{attrs};")

    def _state(self, state_id: str, pad: str) -> None:
        node = self.chart.states[state_id]
        if node.kind == "history":
            shape = "doublecircle" if node.history_type == "deep" else "circle"
            label = "H*" if node.history_type == "deep" else "H"
            self.lines.append(f"{pad}{_quote(state_id)} [shape={shape}, label={_quote(label)}];")
            return
        if not node.children:
            shape = ", peripheries=2" if node.kind == "final" else ""
            label = _quote(_state_label(node))
            self.lines.append(f"{pad}{_quote(state_id)} [label={label}{shape}];")
            return
        style = "dashed" if node.kind == "parallel" else "rounded"
        self.lines += [
            f"{pad}subgraph cluster_{state_id} {{",
            f"{pad}  label={_quote(_state_label(node))}; style={style};",
            f"{pad}  {_quote(self.anchor(state_id))} [shape=point, style=invis, "
            'width=0.01, label=""];',
        ]
        if node.kind == "state":
            self._entry(state_id, node.initial, pad + "  ")
        for child in node.children:
            self._state(child, pad + "  ")
        self.lines.append(f"{pad}}}")

    def _edge(self, t: Transition) -> None:
        source = self.chart.states[t.source]
        attrs = []
        label = edge_label(t)
        if label:
            attrs.append(f"label={_quote(label)}")
        targets = t.targets or (t.source,)
        for target in targets:
            extra = list(attrs)
            if self.chart.states.get(target) is None:
                continue
            inside = t.source in self.chart.ancestors(target)
            if source.children and not inside:
                extra.append(f"ltail=cluster_{t.source}")
            outside = target in self.chart.ancestors(t.source)
            if self.chart.states[target].children and target != t.source and not outside:
                extra.append(f"lhead=cluster_{target}")
            if not t.targets:
                extra.append("style=dotted")
            text = f" [{', '.join(extra)}]" if extra else ""
            self.lines.append(
                f"  {_quote(self.anchor(t.source))} -> {_quote(self.anchor(target))}{text};"
            )


def to_dot(chart: Chart) -> str:
    """Graphviz DOT text of ``chart`` (clusters for compound and parallel states)."""
    return _Dot(chart).render()


def to_mermaid(chart: Chart) -> str:
    """Mermaid ``stateDiagram-v2`` text; parallel regions are separated by ``--``."""
    lines = ["stateDiagram-v2"]

    def state(state_id: str, pad: str) -> None:
        node = chart.states[state_id]
        if node.kind == "history" or not node.children:
            return
        lines.append(f"{pad}state {state_id} {{")
        if node.kind == "state":
            lines.extend(f"{pad}  [*] --> {target}" for target in node.initial)
        regions = [c for c in node.children if chart.states[c].kind != "history"]
        for index, child in enumerate(regions):
            if node.kind == "parallel" and index:
                lines.append(f"{pad}  --")
            if node.kind == "parallel" and not chart.states[child].children:
                lines.append(f"{pad}  {child}")
            state(child, pad + "  ")
        lines.append(f"{pad}}}")

    lines.extend(f"  [*] --> {target}" for target in chart.initial)
    for state_id in chart.top:
        state(state_id, "  ")
    for t in chart.transitions:
        label = edge_label(t).replace(":", " ")
        for target in t.targets or (t.source,):
            lines.append(f"  {t.source} --> {target}" + (f" : {label}" if label else ""))
    for node in chart.states.values():
        if node.kind == "final" and node.parent is None:
            lines.append(f"  {node.id} --> [*]")
    return "\n".join(lines) + "\n"


def _engine_machine(chart: Chart):
    return chart.build(guard=lambda _flag: False, call=lambda _op: None).machine


def engine_dot(chart: Chart) -> str:
    """DOT text from python-statemachine's ``contrib.diagram`` (needs pydot)."""
    if importlib.util.find_spec("pydot") is None:
        raise ChartError(
            "the statemachine renderer needs pydot (pip install pydot); or use --renderer slamrt",
            path=chart.path,
        )
    from statemachine.contrib.diagram import DotGraphMachine

    return DotGraphMachine(_engine_machine(chart)).get_graph().to_string()


def engine_mermaid(chart: Chart) -> str:
    """Mermaid text from python-statemachine's ``contrib.diagram``."""
    from statemachine.contrib.diagram import MermaidGraphMachine

    return MermaidGraphMachine(_engine_machine(chart)).get_mermaid()
