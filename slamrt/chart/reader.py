"""Turn a structurally checked lxml tree into the :class:`~slamrt.chart.model.Chart` data.

Each state, transition, action and declared user event (``<slam:event>``) keeps its line and
column. Guards are parsed here (a parse failure is reported at the offending character);
references (targets, initial states) are kept as written and checked later by
:mod:`slamrt.chart.checks`. In a trusted chart the elements that run expressions are converted
to the engine's IR by :mod:`slamrt.chart.trusted`.
"""

from __future__ import annotations

from lxml import etree

from slamrt.chart import trusted as trusted_ir
from slamrt.chart.diagnostics import Report
from slamrt.chart.guards import GuardSyntaxError, parse_guard
from slamrt.chart.model import (
    Action,
    Call,
    Chart,
    Log,
    Raise,
    Send,
    StateNode,
    Transition,
    Trusted,
    UserEvent,
)
from slamrt.chart.structure import element_name
from slamrt.chart.xmlread import SourceMap

_STATE_TAGS = ("state", "parallel", "final", "history")


class ChartReader:
    """Reads one ``<scxml>`` element; problems go to ``report``."""

    def __init__(
        self, smap: SourceMap, report: Report, trusted: bool, base_dir: str | None = None
    ) -> None:
        self.smap = smap
        self.report = report
        self.trusted = trusted
        self.base_dir = base_dir  # folder that relative src references resolve against
        self.states: dict[str, StateNode] = {}
        self._auto = 0
        self._index = 0

    def read(self, root: etree._Element, path: str) -> Chart:
        top: list[str] = []
        events: list[UserEvent] = []
        for child in root:
            name = element_name(child)
            if name in _STATE_TAGS:
                top.append(self._state(child, None))
            elif name == "slam:event":
                events.append(UserEvent((child.get("name") or "").strip(), self.smap.where(child)))
        initial = tuple((root.get("initial") or "").split())
        if not initial and top:
            initial = (top[0],)
        chart = Chart(
            path=path,
            name=root.get("name"),
            states=self.states,
            top=top,
            initial=initial,
            trusted=self.trusted,
            where=self.smap.where(root),
            base_dir=self.base_dir,
            user_events=tuple(events),
        )
        if self.trusted:
            chart.datamodel = trusted_ir.datamodel(root, self.base_dir)
        return chart

    def _new_id(self, element: etree._Element) -> str:
        state_id = element.get("id")
        if state_id:
            return state_id
        self._auto += 1
        return f"__state{self._auto}"

    def _state(self, element: etree._Element, parent: str | None) -> str:
        kind = element_name(element) or "state"
        state_id = self._new_id(element)
        where = self.smap.where(element)
        node = StateNode(id=state_id, kind=kind, parent=parent, where=where)
        if state_id in self.states:
            first = self.states[state_id].where
            self.report.error(
                self.smap.attribute(element, "id"),
                f"duplicate state id '{state_id}' (first defined at line {first.line})",
            )
            state_id = f"{state_id}__dup{where.line}_{where.column}"
            node.id = state_id
            node.extra["duplicate"] = True
        self.states[state_id] = node
        if kind == "history":
            node.history_type = element.get("type", "shallow")
        for child in element:
            name = element_name(child)
            if name in _STATE_TAGS:
                node.children.append(self._state(child, state_id))
            elif name == "onentry":
                node.onentry.append(self._block(child))
            elif name == "onexit":
                node.onexit.append(self._block(child))
            elif name == "transition":
                node.transitions.append(self._transition(child, state_id))
            elif name == "initial":
                for sub in child:
                    if element_name(sub) == "transition":
                        node.initial_transition = self._transition(sub, state_id, initial=True)
                        node.initial_where = self.smap.where(sub)
            elif name == "donedata" and self.trusted:
                node.extra["donedata"] = trusted_ir.donedata(child)
            elif name == "invoke" and self.trusted:
                node.extra.setdefault("invoke", []).append(trusted_ir.invoke(child, self.base_dir))
        attr = element.get("initial")
        if attr is not None and node.initial_transition is not None:
            self.report.error(
                self.smap.attribute(element, "initial"),
                f"state '{state_id}' has both an 'initial' attribute and an <initial> element; "
                "keep one",
            )
        if attr is not None and kind == "state":
            node.initial = tuple(attr.split())
            node.initial_where = self.smap.attribute(element, "initial")
        elif node.initial_transition is not None:
            node.initial = node.initial_transition.targets
        elif kind == "state":
            real = [c for c in node.children if self.states[c].kind != "history"]
            node.initial = tuple(real[:1])
        return state_id

    def _transition(
        self, element: etree._Element, source: str, initial: bool = False
    ) -> Transition:
        cond = element.get("cond")
        guard = None
        if cond is not None and not self.trusted:
            try:
                guard = parse_guard(cond)
            except GuardSyntaxError as exc:
                self.report.error(self.smap.attribute(element, "cond", exc.offset), exc.message)
        self._index += 1
        event = element.get("event")
        return Transition(
            source=source,
            event=event.strip() if event and event.strip() else None,
            cond=cond,
            guard=guard,
            targets=tuple((element.get("target") or "").split()),
            internal=element.get("type") == "internal",
            actions=self._block(element),
            where=self.smap.where(element),
            index=-1 if initial else self._index,
            cond_at=self.smap.attribute(element, "cond", 0) if cond is not None else None,
            target_at=self.smap.attribute(element, "target")
            if element.get("target") is not None
            else None,
        )

    def _block(self, element: etree._Element) -> tuple[Action, ...]:
        out: list[Action] = []
        for child in element:
            name = element_name(child)
            if name is None or not isinstance(child.tag, str):
                continue
            where = self.smap.where(child)
            if name == "slam:call":
                out.append(Call(child.get("op", ""), where))
            elif name == "raise":
                out.append(Raise(child.get("event", ""), where))
            elif name == "log":
                expr = child.get("expr") if self.trusted else None
                out.append(Log(child.get("label"), expr, where))
            elif name == "send" and set(child.attrib) <= {"event", "delay"} and len(child) == 0:
                out.append(Send(child.get("event", ""), child.get("delay"), where))
            elif self.trusted and name not in _STATE_TAGS:
                ir = trusted_ir.action(child)
                if ir is not None:
                    out.append(Trusted(ir, where))
        return tuple(out)
