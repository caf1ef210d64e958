"""Reading a config file: TOML in, a resolved ``SlamrtConfig`` out, or one precise ConfigError.

Every error names the key path (``components.tracker.voxl_size``), the file and the line of the
key, and for unknown names lists the valid choices with a did-you-mean. Plugin parameters are
validated by the plugin's own ``Params`` model; roles the file leaves out get the default plugin.

What a config may name is limited: the file is a regular UTF-8 file of at most
:data:`MAX_CONFIG_BYTES`, its tables nest at most :data:`MAX_DEPTH` deep, every number a plugin
gets is finite and of a plausible magnitude (:mod:`slamrt.config.types`, checked again here for
plugins whose ``Params`` do not derive from ``ParamsModel``), the run settings (output paths,
a saved atlas) are refused, and a chart file must be a regular ``.scxml`` file.
"""

from __future__ import annotations

import difflib
import inspect
import os
import re
import stat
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
    SourceConfig,
)
from slamrt.config.tomllines import key_lines, line_of
from slamrt.config.types import check_magnitude, run_settings
from slamrt.errors import ConfigError, PluginError
from slamrt.io.sources import ReaderOptionError

_TOML_POSITION = re.compile(r"\(at line (\d+), column (\d+)\)")

#: The largest config file read, in bytes (the shipped configs are a few KB).
MAX_CONFIG_BYTES = 1 << 20
#: The deepest nesting of tables and arrays in a config (the plugins' Params nest 3 deep).
MAX_DEPTH = 32
#: The suffix of a chart file a config may name.
CHART_SUFFIX = ".scxml"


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
        except RecursionError as exc:
            raise ConfigError(
                f"not valid TOML: arrays or tables nested more than {MAX_DEPTH} deep", path=path
            ) from exc
        except tomllib.TOMLDecodeError as exc:
            found = _TOML_POSITION.search(str(exc))
            line, column = (int(found.group(1)), int(found.group(2))) if found else (None, None)
            message = _TOML_POSITION.sub("", str(exc)).strip()
            raise ConfigError(
                f"not valid TOML: {message}", path=path, line=line, column=column
            ) from exc
        deep = _too_deep(self.data)
        if deep is not None:
            raise self.error(deep, f"nested more than {MAX_DEPTH} deep")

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
        try:  # [source]: the reader and its options, checked against the readers' Params
            source = SourceConfig.from_table(self.data.get("source", {}))
        except ReaderOptionError as exc:
            raise self.error(("source", *exc.key), exc.message) from exc
        bad = _implausible_number(source.options)
        if bad is not None:
            raise self.error(("source", *bad[0]), bad[1])
        return SlamrtConfig(chart=chart, components=ComponentsConfig(**choices), source=source)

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
            resolved = path.resolve()
            if path.suffix != CHART_SUFFIX or resolved.suffix != CHART_SUFFIX:
                raise self.error(
                    ("chart",), f"a chart file ends in {CHART_SUFFIX}, not {str(resolved)!r}"
                )
            return str(resolved)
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
        for key in run_settings(model):
            if key in table:
                raise self.error(
                    (*where, key),
                    "set by the run, not by a config (outputs go under -o, a saved atlas "
                    "comes from --atlas): remove this key",
                )
        # unknown keys are refused even when the plugin's Params model would ignore them
        self.unknown_keys(where, table, ["plugin", *_fields_at(model, ())])
        try:
            params = model.model_validate(table)
        except ValidationError as exc:
            raise self.params_error(where, model, exc) from exc
        except (ArithmeticError, ValueError, TypeError) as exc:  # raised by a plugin's validator
            raise self.error(where, f"bad value: {exc}") from exc
        bad = _implausible_number(params.model_dump(mode="python"))
        if bad is not None:
            key, reason = bad
            raise self.error((*where, *key), reason)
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
                message = str(error["msg"]).removeprefix("Value error, ")
                text = f"{message} (got {error.get('input')!r})"
            messages.append((key, text))
        head_key, head = messages[0]
        more = "".join(f"; also {'.'.join(map(str, k))}: {t}" for k, t in messages[1:])
        return self.error(head_key, head + more)


def _too_deep(data: Any) -> tuple[str | int, ...] | None:
    """The key path of a value nested more than ``MAX_DEPTH`` deep in ``data``, or None."""
    stack: list[tuple[tuple[str | int, ...], Any]] = [((), data)]
    while stack:
        key, value = stack.pop()
        if len(key) > MAX_DEPTH:
            return key
        if isinstance(value, dict):
            stack.extend(((*key, k), v) for k, v in value.items())
        elif isinstance(value, list):
            stack.extend(((*key, i), v) for i, v in enumerate(value))
    return None


def _implausible_number(data: Any, key: tuple[str | int, ...] = ()) -> Any:
    """``(key path, reason)`` of the first number in ``data`` that ``check_magnitude`` refuses
    (inf, nan, or beyond the plausible magnitude), or None."""
    if isinstance(data, dict):
        items: Iterable[tuple[str | int, Any]] = data.items()
    elif isinstance(data, list | tuple):
        items = enumerate(data)
    else:
        try:
            check_magnitude(data)
        except ValueError as exc:
            return key, f"{exc} (got {data!r})"
        return None
    for k, value in items:
        found = _implausible_number(value, (*key, k))
        if found is not None:
            return found
    return None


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
        info = os.stat(path)
        if not stat.S_ISREG(info.st_mode):
            raise ConfigError(
                "config is not a regular file (a FIFO, device or folder is not read)", path=path
            )
        if info.st_size > MAX_CONFIG_BYTES:
            raise ConfigError(
                f"config is {info.st_size} bytes, over the limit of {MAX_CONFIG_BYTES}", path=path
            )
        data = path.read_bytes()
    except OSError as exc:
        raise ConfigError(f"cannot read config: {exc.strerror or exc}", path=path) from exc
    try:
        text = data.decode("utf-8")
    except UnicodeDecodeError as exc:
        line = data.count(b"\n", 0, exc.start) + 1
        raise ConfigError(
            f"not UTF-8 text (byte {exc.start}: {exc.reason}); a config is a UTF-8 TOML file",
            path=path,
            line=line,
        ) from exc
    return parse_config(text, path=path)


def default_config() -> SlamrtConfig:
    """The config used when none is given: ``DEFAULT_PLUGINS`` with their default parameters."""
    return parse_config("", path="<default config>", base_dir=Path.cwd())
