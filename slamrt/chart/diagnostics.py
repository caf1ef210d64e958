"""Diagnostics: one problem of a chart, with file, line, column, severity and message.

Every check appends to a :class:`Report` instead of raising, so a user sees every problem of a
chart at once (up to :data:`MAX_DIAGNOSTICS`); :meth:`Report.raise_if_errors` turns the errors
into one ``ChartError``.
"""

from __future__ import annotations

from dataclasses import dataclass, field

from slamrt.errors import ChartError

#: Most diagnostics kept for one chart; the last one says that more were found.
MAX_DIAGNOSTICS = 1000
_MORE = f"more than {MAX_DIAGNOSTICS - 1} problems; the rest are not listed (fix these first)"


@dataclass(frozen=True, order=True)
class Diagnostic:
    """One problem; ``str()`` is ``path:line:col: error: message``."""

    path: str
    line: int
    column: int
    severity: str  # "error" | "warning"
    message: str

    def __str__(self) -> str:
        return f"{self.path}:{self.line}:{self.column}: {self.severity}: {self.message}"

    def to_json(self) -> dict[str, object]:
        return {
            "path": self.path,
            "line": self.line,
            "column": self.column,
            "severity": self.severity,
            "message": self.message,
        }


@dataclass
class Report:
    """The diagnostics of one chart, in the order the checks found them."""

    path: str
    items: list[Diagnostic] = field(default_factory=list)

    def error(self, where: object, message: str) -> None:
        self._add(where, "error", message)

    def warning(self, where: object, message: str) -> None:
        self._add(where, "warning", message)

    def _add(self, where: object, severity: str, message: str) -> None:
        line = getattr(where, "line", 0) or 0
        column = getattr(where, "column", 0) or 0
        if len(self.items) >= MAX_DIAGNOSTICS:
            last = self.items[-1]
            if severity == "error" and last.severity != "error":  # keep the verdict right
                self.items[-1] = Diagnostic(self.path, last.line, last.column, "error", _MORE)
            return
        if len(self.items) == MAX_DIAGNOSTICS - 1:
            message = _MORE
        self.items.append(Diagnostic(self.path, line, column, severity, message))

    @property
    def errors(self) -> list[Diagnostic]:
        return [d for d in self.items if d.severity == "error"]

    def raise_if_errors(self) -> None:
        errors = self.errors
        if not errors:
            return
        body = "\n".join(str(d) for d in errors)
        noun = "error" if len(errors) == 1 else "errors"
        exc = ChartError(f"chart has {len(errors)} {noun}:\n{body}", path=self.path)
        exc.diagnostics = list(self.items)  # type: ignore[attr-defined]
        raise exc
