"""Executable content as the callables python-statemachine runs.

- :class:`Block`: one ``onentry``/``onexit``/transition body; ``<slam:call op>`` becomes
  ``call("role.operation")`` (after ``listener.on_action(op)`` if the listener has it);
- :class:`Report`: first callable of each transition built for a listener with
  ``on_transition``; it names its own transition, so each transition taken is reported once
  (python-statemachine re-runs the outer transition's generic listener callbacks for every
  compound state the transition enters by default, which a listener cannot tell apart);
- ``<send event delay>`` with a positive delay goes to ``schedule(event, seconds)`` (the
  machine's :class:`~slamrt.chart.machine.DelayedEvents`, never a wall-clock wait); without a
  delay the event joins the machine's external queue at once;
- ``<log>`` goes to the Python logger ``slamrt.chart`` (level INFO), never to stdout; in a
  trusted chart a ``<log>`` nested in ``<if>``/``<foreach>``/``<finalize>`` reaches the engine
  as a marked ``<script>`` (:data:`LOG_SCRIPT`) that :class:`TrustedEvaluator` turns into the
  same logging call.
"""

from __future__ import annotations

import json
import logging
from collections.abc import Callable
from typing import Any

from statemachine.io import model as ir
from statemachine.io.actions import CallableAction, create_action_callable
from statemachine.io.evaluators import PythonEvaluator

from slamrt.chart.checks import delay_seconds
from slamrt.chart.model import Action, Call, Log, Raise, Send, Transition

logger = logging.getLogger("slamrt.chart")

#: Content prefix of the ``<script>`` that stands for a nested ``<log>`` of a trusted chart;
#: the rest is the JSON list ``[label, expr]``.
LOG_SCRIPT = "#slamrt:log\n"


def log_step(label: str | None, expr: str | None, evaluator: Any) -> Callable[..., None]:
    """A ``<log label expr>``: ``label: repr(value)`` (or either alone) to ``slamrt.chart``."""
    value_of = evaluator.compile_value(expr) if expr else None

    def log(*args: Any, **kwargs: Any) -> None:
        if value_of is None:
            logger.info("%s", label or "")
        elif label:
            logger.info("%s: %r", label, value_of(*args, **kwargs))
        else:
            logger.info("%r", value_of(*args, **kwargs))

    return log


class TrustedEvaluator(PythonEvaluator):
    """The engine's Python evaluator, with nested ``<log>`` scripts sent to logging."""

    def compile_script(self, content: str) -> Callable[..., Any]:
        if content.startswith(LOG_SCRIPT):
            label, expr = json.loads(content[len(LOG_SCRIPT) :])
            return log_step(label, expr, self)
        return super().compile_script(content)


def _action_name(action: Action) -> str:
    if isinstance(action, Call):
        return action.op
    if isinstance(action, Raise | Send):
        return f"^{action.event}"
    if isinstance(action, Log):
        return f"log {action.label or ''}".strip()
    return type(action.ir).__name__


class Block(CallableAction):
    """One block of actions (``onentry``, ``onexit`` or a transition's body).

    ``listener`` may be None or lack ``on_action``: then calls are not announced.
    """

    def __init__(
        self, actions: tuple[Action, ...], evaluator: Any, call, listener, schedule=None
    ) -> None:
        super().__init__()
        self.action = actions
        self._steps = [self._step(a, evaluator, call, listener, schedule) for a in actions]

    @staticmethod
    def _step(action: Action, evaluator: Any, call, listener, schedule) -> Callable[..., Any]:
        if isinstance(action, Call):
            op = action.op
            notify = getattr(listener, "on_action", None)
            if notify is None:
                return lambda *a, **k: call(op)

            def notify_and_call(*args: Any, **kwargs: Any) -> None:
                notify(op)
                call(op)

            return notify_and_call
        if isinstance(action, Raise):
            return create_action_callable(ir.RaiseAction(event=action.event), evaluator)
        if isinstance(action, Send):
            seconds = delay_seconds(action.delay) if action.delay else 0.0
            if seconds > 0 and schedule is not None:
                event = action.event
                return lambda *a, **k: schedule(event, seconds)
            # no scheduler (a trusted chart): the engine's own timer keeps the delay
            send = ir.SendAction(
                event=action.event, delay=action.delay if schedule is None else None
            )
            return create_action_callable(send, evaluator)
        if isinstance(action, Log):
            return log_step(action.label, action.expr, evaluator)
        return create_action_callable(action.ir, evaluator)

    def __str__(self) -> str:  # how diagrams and logs name the block
        return ", ".join(_action_name(a) for a in self.action)

    def __call__(self, *args: Any, **kwargs: Any) -> None:
        for step in self._steps:
            step(*args, **kwargs)


class Report(CallableAction):
    """Tells the listener ``on_transition(source, event, targets)`` about ITS transition.

    Only the transition's own content runs it; the default-entry content of the compound
    states a transition enters belongs to their ``<initial>`` transitions, which get no
    Report, so nothing is heard twice.
    """

    def __init__(self, transition: Transition, notify: Callable[..., None]) -> None:
        super().__init__()
        self.action = ()
        self._source = transition.source
        self._targets = transition.targets
        self._notify = notify

    def __str__(self) -> str:
        return ""

    def __call__(self, *args: Any, **kwargs: Any) -> None:
        event = kwargs.get("event")
        name = getattr(event, "id", None) or (str(event) if event else None)
        self._notify(self._source, name, self._targets)
