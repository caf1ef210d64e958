"""Reading a config file: TOML in, a resolved ``SlamrtConfig`` out, or one precise ConfigError.

Every error names the key path (``components.tracker.voxl_size``), the file and the line of the
key, and for unknown names lists the valid choices with a did-you-mean. Plugin parameters are
validated by the plugin's own ``Params`` model; roles the file leaves out get the default plugin.
"""

from __future__ import annotations

import difflib
import inspect
import re
import tomllib
from collections.abc import Iterable, Mapping, Sequence
from pathlib import Path
from typing import Any

from pydantic import BaseModel, ValidationError

from slamrt.chart.loader import looks_like_path, shipped_charts
from slamrt.components.registry import load_plugin, plugin_names
from slamrt.components.roles import ROLES
from slamrt.config.model import (
    DEFAULT_CHART,
    DEFAULT_PLUGINS,
    ComponentConfig,
    ComponentsConfig,
    SlamrtConfig,
)
from slamrt.config.tomllines import key_lines, line_of
from slamrt.errors import ConfigError, PluginError

_TOML_POSITION = re.compile(r"\(at line (\d+), column (\d+)\)")


def did_you_mean(word: str, choices: Iterable[str]) -> str:
    """`` (did you mean 'x'?)`` for the closest choice, or an empty string."""
    choices = list(choices)
    close = difflib.get_close_matches(word, choices, n=1, cutoff=0.6)
    close = close or [c for c in choices if len(word) >= 3 and c.startswith(word)][:1]
    return f" (did you mean {close[0]!r}?)" if close else ""


class _Reader:
    """Validation of one TOML document, remembering where its keys are."""

    def __init__(self, text: str, path: str | Path, base_dir: Path) -> None:
        self.path = str(path)
        self.base_dir = base_dir
        self.lines = key_lines(text)
        try:
            self.data = tomllib.loads(text)
        except tomllib.TOMLDecodeError as exc:
            found = _TOML_POSITION.search(str(exc))
            line, column = (int(found.group(1)), int(found.group(2))) if found else (None, None)
            message = _TOML_POSITION.sub("", str(exc)).strip()
            raise ConfigError(
                f"not valid TOML: {message}", path=path, line=line, column=column
            ) from exc

    def error(self, key: Sequence[str | int], message: str) -> ConfigError:
        dotted = ".".join(str(k) for k in key)
        return ConfigError(f"{dotted}: {message}", path=self.path, line=line_of(self.lines, key))

    def unknown_keys(
        self, where: Sequence[str], table: Mapping[str, Any], valid: Sequence[str]
    ) -> None:
        for key in table:
            if key not in valid:
                raise self.error(
                    (*where, key),
                    f"unknown key; valid keys: {', '.join(valid)}{did_you_mean(key, valid)}",
                )

    def read(self) -> SlamrtConfig:
        self.unknown_keys((), self.data, list(SlamrtConfig.model_fields))
        chart = self.chart(self.data.get("chart", DEFAULT_CHART), given="chart" in self.data)
        components = self.data.get("components", {})
        if not isinstance(components, dict):
            raise self.error(("components",), "must be a table of [components.<role>] tables")
        self.unknown_keys(("components",), components, ROLES)
        choices = {role: self.component(role, components.get(role, {})) for role in ROLES}
        return SlamrtConfig(chart=chart, components=ComponentsConfig(**choices))

    def chart(self, value: Any, *, given: bool) -> str:
        if not isinstance(value, str) or not value:
            raise self.error(("chart",), f"must be a chart name or a path, not {value!r}")
        if not given:
            return value
        shipped = shipped_charts()
        if value in shipped:
            return value
        if looks_like_path(value):
            path = Path(value).expanduser()
            path = path if path.is_absolute() else self.base_dir / path
            if not path.is_file():
                raise self.error(("chart",), f"no chart file {str(path)!r}")
            return str(path.resolve())
        names = sorted(shipped)
        raise self.error(
            ("chart",),
            f"unknown chart {value!r}; shipped: {', '.join(names) or 'none'}"
            f"{did_you_mean(value, names)} (or give the path of a .scxml file)",
        )

    def component(self, role: str, table: Any) -> ComponentConfig:
        where = ("components", role)
        if not isinstance(table, dict):
            raise self.error(where, "must be a table with 'plugin' and the plugin's parameters")
        name = table.get("plugin", DEFAULT_PLUGINS[role])
        if not isinstance(name, str):
            raise self.error((*where, "plugin"), f"must be a plugin name, not {name!r}")
        installed = plugin_names(role)
        if name not in installed and "plugin" not in table and name == DEFAULT_PLUGINS[role]:
            raise self.error(
                (*where, "plugin"),
                f"the default {role} {name!r} (DEFAULT_PLUGINS) is not installed; installed: "
                f"{', '.join(installed) or 'none'}: name one with [components.{role}] plugin",
            )
        if name not in installed:
            raise self.error(
                (*where, "plugin"),
                f"unknown {role} {name!r}; installed: {', '.join(installed) or 'none'}"
                f"{did_you_mean(name, installed)}",
            )
        try:
            cls = load_plugin(role, name)
        except PluginError as exc:
            exc.path, exc.line = self.path, line_of(self.lines, (*where, "plugin"))
            raise
        model = _params_model(role, name, cls)
        table = {key: value for key, value in table.items() if key != "plugin"}
        # unknown keys are refused even when the plugin's Params model would ignore them
        self.unknown_keys(where, table, ["plugin", *_fields_at(model, ())])
        try:
            params = model.model_validate(table)
        except ValidationError as exc:
            raise self.params_error(where, model, exc) from exc
        return ComponentConfig(plugin=name, params=params)

    def params_error(
        self, where: tuple[str, ...], model: type[BaseModel], exc: ValidationError
    ) -> ConfigError:
        messages: list[tuple[tuple[str | int, ...], str]] = []
        for error in exc.errors():
            loc = tuple(error["loc"])
            key = (*where, *loc)
            if error["type"] == "extra_forbidden":
                valid = ["plugin"] if len(loc) == 1 else []
                valid += _fields_at(model, loc[:-1])
                text = (
                    f"unknown key; valid keys: {', '.join(valid)}"
                    f"{did_you_mean(str(loc[-1]), valid)}"
                )
            elif error["type"] == "missing":
                text = "missing required key"
            else:
                text = f"{error['msg']} (got {error.get('input')!r})"
            messages.append((key, text))
        head_key, head = messages[0]
        more = "".join(f"; also {'.'.join(map(str, k))}: {t}" for k, t in messages[1:])
        return self.error(head_key, head + more)


def _params_model(role: str, name: str, cls: type) -> type[BaseModel]:
    """The plugin class's ``Params`` model.

    Raises:
        PluginError: ``Params`` is not a pydantic model, or it has a field ``plugin``.
    """
    model = inspect.getattr_static(cls, "Params", None)
    if not (isinstance(model, type) and issubclass(model, BaseModel)):
        raise PluginError(f"{role} plugin {name!r}: its Params is not a pydantic model")
    if "plugin" in model.model_fields:
        raise PluginError(f"{role} plugin {name!r}: its Params may not have a field 'plugin'")
    return model


def _fields_at(model: type[BaseModel], loc: Sequence[str | int]) -> list[str]:
    """Field names of the (nested) model reached by following ``loc`` from ``model``."""
    current: Any = model
    for part in loc:
        field = getattr(current, "model_fields", {}).get(part)
        if field is None or not isinstance(field.annotation, type):
            return []
        current = field.annotation
    fields = getattr(current, "model_fields", {})
    return [f.alias or name for name, f in fields.items()]


def parse_config(
    text: str, *, path: str | Path = "<config>", base_dir: str | Path | None = None
) -> SlamrtConfig:
    """Validate a config given as TOML text.

    Args:
        text: the TOML document.
        path: its file name, for messages.
        base_dir: where relative chart paths start (default: the folder of ``path``).

    Raises:
        ConfigError: bad TOML, unknown key, unknown plugin or chart, or a bad value; the
            message names the key path and lists valid choices, ``line`` is the key's line.
        PluginError: the chosen plugin is installed but broken (with the config's line).
    """
    base = Path(base_dir) if base_dir is not None else Path(path).parent
    return _Reader(text, path, base).read()


def load_config(path: str | Path | None = None) -> SlamrtConfig:
    """Read a config file; ``None`` gives the default config (every role its default plugin)."""
    if path is None:
        return default_config()
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except OSError as exc:
        raise ConfigError(f"cannot read config: {exc.strerror or exc}", path=path) from exc
    return parse_config(text, path=path)


def default_config() -> SlamrtConfig:
    """The config used when none is given: ``DEFAULT_PLUGINS`` with their default parameters."""
    return parse_config("", path="<default config>", base_dir=Path.cwd())
