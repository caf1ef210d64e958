"""Build a running machine from a :class:`~slamrt.chart.model.Chart` on python-statemachine.

The chart is converted to the engine's format-neutral IR (``statemachine.io.model``) and
compiled by the engine's own ``DefinitionBuilder``: SCXML semantics (entry order, conflicts,
eventless transitions, internal queue, history, done events) are the engine's, not ours.
What we supply:

- an evaluator that turns a guard's text into a closure over our guard AST and the caller's
  ``guard(flag) -> bool`` (never ``eval``); trusted charts get the engine's Python evaluator;
- each ``onentry``/``onexit``/transition block as one callable that runs its actions in
  document order, ``<slam:call op>`` becoming ``call("role.operation")``
  (:mod:`slamrt.chart.actions`), preceded, for a listener with ``on_transition``, by a
  callable that reports that transition (once per transition taken).
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

from statemachine.exceptions import InvalidDefinition
from statemachine.io import model as ir
from statemachine.io.builder import DefinitionBuilder
from statemachine.io.class_factory import create_machine_class_from_definition
from statemachine.io.interpreter import Interpreter

from slamrt.chart.actions import Block, Report, TrustedEvaluator
from slamrt.chart.guards import compile_guard, parse_guard
from slamrt.chart.machine import ChartMachine, DelayedEvents, Listener
from slamrt.chart.model import Action, Chart, StateNode, Transition
from slamrt.errors import ChartError


class FlagEvaluator:
    """Evaluator port for untrusted charts: guards over flags, nothing else."""

    def __init__(self, guard: Callable[[str], bool]) -> None:
        self._guard = guard

    def compile_bool(self, expr: str) -> Callable[..., bool]:
        check = compile_guard(parse_guard(expr), self._guard)

        def cond(*args: Any, **kwargs: Any) -> bool:
            return check()

        return cond

    def compile_value(self, expr: str) -> Callable[..., Any]:
        raise InvalidDefinition(f"expression {expr!r} needs a trusted chart")

    def compile_script(self, content: str) -> Callable[..., Any]:
        raise InvalidDefinition("<script> needs a trusted chart")

    def eval_literal(self, content: str) -> Any:
        return content

    def ensure_external_src_allowed(self, descriptor: str) -> None:
        raise InvalidDefinition(f"{descriptor} needs a trusted chart")


class _Hooks:
    """Runtime hooks for untrusted charts: no system variables, no invoke."""

    def __init__(self, chart: Chart, catch_errors: bool) -> None:
        self._chart = chart
        self._catch = catch_errors

    def initial_enter_prefix(self, is_invoked: bool) -> list:
        return []

    def definition_kwargs(self, definition: ir.StateMachineDefinition) -> dict[str, Any]:
        return {
            "validate_disconnected_states": False,
            "validate_trap_states": False,
            "validate_final_reachability": False,
            "start_configuration_values": list(definition.initial_states),
            "catch_errors_as_events": self._catch,
        }

    def make_invoker(self, invoke_def: ir.InvokeDefinition) -> Any:
        raise InvalidDefinition("<invoke> needs a trusted chart")


class TrustedInterpreter(Interpreter):
    """The engine's interpreter (system variables, invoke) for trusted charts.

    Invoked children (``<invoke src>``, and a ``srcexpr`` known only at run time) resolve
    relative paths against ``base_dir``, the parent chart's folder, not the working directory.
    """

    def __init__(self, *, reader: Any, evaluator: Any, base_dir: str | None = None) -> None:
        super().__init__(reader=reader, evaluator=evaluator)
        self.base_dir = base_dir

    def make_invoker(self, invoke_def: ir.InvokeDefinition) -> Any:
        invoker = super().make_invoker(invoke_def)
        if self.base_dir is not None:
            invoker._base_dir = self.base_dir
        return invoker

    def definition_kwargs(self, definition: ir.StateMachineDefinition) -> dict[str, Any]:
        return {**super().definition_kwargs(definition), "catch_errors_as_events": True}


def to_definition(
    chart: Chart,
    make_block: Callable[[tuple[Action, ...]], Any],
    report: Callable[[Transition], Any] | None = None,
):
    """The chart as the engine's IR; actions become ``make_block`` callables (refs), and each
    transition but the ``<initial>`` ones starts with ``report(t)`` when given."""
    marked = set(chart.initial)
    for node in chart.states.values():
        marked.update(node.initial)

    def transition(t: Transition, initial: bool = False) -> ir.Transition:
        refs = [report(t)] if report is not None and not initial else []
        if t.actions:
            refs.append(make_block(t.actions))
        return ir.Transition(
            # a targetless transition exits nothing, internal or not (the engine refuses the pair)
            target=" ".join(t.targets) or None,
            internal=t.internal and bool(t.targets),
            initial=initial,
            event=t.event,
            cond=t.cond,
            on_refs=refs,
        )

    def state(node: StateNode) -> ir.State:
        out = ir.State(
            id=node.id,
            initial=node.id in marked,
            final=node.kind == "final",
            parallel=node.kind == "parallel",
        )
        out.transitions = [transition(t) for t in node.transitions]
        if node.initial_transition is not None:
            out.transitions.append(transition(node.initial_transition, initial=True))
        elif node.initial and node.initial_where is not None:
            out.transitions.append(ir.Transition(target=" ".join(node.initial), initial=True))
        out.enter_refs = [make_block(b) for b in node.onentry if b]
        out.exit_refs = [make_block(b) for b in node.onexit if b]
        out.donedata = node.extra.get("donedata")
        out.invocations = list(node.extra.get("invoke", ()))
        for child_id in node.children:
            child = chart.states[child_id]
            if child.kind == "history":
                out.history[child.id] = ir.HistoryState(
                    id=child.id,
                    type=child.history_type,  # type: ignore[arg-type]
                    transitions=[transition(t) for t in child.transitions],
                )
            else:
                out.states[child.id] = state(child)
        return out

    definition = ir.StateMachineDefinition(
        name=chart.name, initial_states=list(chart.initial), datamodel=chart.datamodel
    )
    for top_id in chart.top:
        definition.states[top_id] = state(chart.states[top_id])
    return definition


def build_class(chart: Chart, *, guard, call, listener: Listener | None = None, schedule=None):
    """The engine's StateChart class for ``chart`` (not yet started); ``schedule(event, s)``
    receives the events of ``<send delay>`` (see :class:`~slamrt.chart.machine.DelayedEvents`)."""
    if chart.trusted:
        evaluator: Any = TrustedEvaluator()
        reader = TrustedReader(evaluator, chart.base_dir)
        runtime = TrustedInterpreter(reader=reader, evaluator=evaluator, base_dir=chart.base_dir)
        builder = runtime._builder
        hooks: Any = runtime
    else:
        evaluator = FlagEvaluator(guard)
        hooks = _Hooks(chart, catch_errors=chart.handles_errors())
        builder = DefinitionBuilder(evaluator=evaluator, hooks=hooks)
    notify = getattr(listener, "on_transition", None)
    definition = to_definition(
        chart,
        # trusted charts (the W3C suite, which runs on its own) keep the engine's own timers
        lambda b: Block(b, evaluator, call, listener, None if chart.trusted else schedule),
        (lambda t: Report(t, notify)) if notify is not None else None,
    )
    try:
        kwargs = builder.build_class_kwargs(definition, is_invoked=False)
        name = chart.name or "chart"
        cls = create_machine_class_from_definition(name, **kwargs)
    except (InvalidDefinition, KeyError, ValueError) as exc:
        raise ChartError(f"the chart cannot be built: {exc}", path=chart.path) from exc
    if chart.trusted:
        runtime.scs[name] = cls
    return cls


def build_machine(chart: Chart, *, guard, call, listener: Listener | None = None) -> ChartMachine:
    """Build and start the machine (entering the initial configuration runs entry actions)."""
    delayed = DelayedEvents()
    cls = build_class(chart, guard=guard, call=call, listener=listener, schedule=delayed.add)
    return ChartMachine(cls, chart, listener, delayed)


class TrustedReader:
    """Reader port for invoked children of trusted charts: through our own loader.

    A child's relative ``src`` references resolve against ``base_dir`` (the parent's folder).
    """

    def __init__(self, evaluator: Any, base_dir: str | None = None) -> None:
        self._evaluator = evaluator
        self._base_dir = base_dir

    def read(self, text: str, *, source_name: str | None = None) -> ir.StateMachineDefinition:
        from slamrt.chart.loader import chart_from_text

        chart = chart_from_text(
            text.encode(), source_name or "<invoked>", trusted=True, base_dir=self._base_dir
        )
        return to_definition(chart, lambda b: Block(b, self._evaluator, None, None))
