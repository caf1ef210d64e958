"""The one exception family of slamrt.

Library code raises these; only the CLI prints them and picks exit codes. Each error may carry
the file, line and column (or frame) it is about, so that a message can point at the input.
"""

from __future__ import annotations

from pathlib import Path


class SlamrtError(Exception):
    """Base of every error slamrt raises on purpose.

    Args:
        message: what went wrong and what was expected instead.
        path: the file the error is about, if any.
        line: 1-based line in ``path``, if known.
        column: 1-based column in ``path``, if known.
    """

    def __init__(
        self,
        message: str,
        *,
        path: str | Path | None = None,
        line: int | None = None,
        column: int | None = None,
    ) -> None:
        super().__init__(message)
        self.message = message
        self.path = None if path is None else str(path)
        self.line = line
        self.column = column

    def __str__(self) -> str:
        where = ""
        if self.path is not None:
            where = self.path
            if self.line is not None:
                where += f":{self.line}"
                if self.column is not None:
                    where += f":{self.column}"
            where += ": "
        return f"{where}{self.message}"


class ChartError(SlamrtError):
    """A chart cannot be read, checked or built."""


class ConfigError(SlamrtError):
    """A config file is malformed or names an unknown key, plugin or value."""


class PluginError(SlamrtError):
    """A plugin cannot be found, imported or does not fulfil its role's interface."""


class ComponentError(SlamrtError):
    """A component operation raised while the engine ran it."""


class DataError(SlamrtError):
    """Input data (a log, a scan folder, a bag, a trajectory) is malformed."""


class MapStoreError(SlamrtError):
    """A saved atlas is missing, truncated, tampered with or of an unknown version."""


class OptimizerError(SlamrtError):
    """A pose graph cannot be read or optimized."""
