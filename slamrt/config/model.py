"""The run configuration as pydantic models, and the one table of default plugins.

A config file (TOML) names the chart and, per role, a plugin and that plugin's parameters::

    chart = "slam"                 # a shipped chart's name, or a path to a .scxml file

    [components.tracker]
    plugin = "kiss_icp"
    voxel_size = 0.12              # validated by the plugin's own Params model

Roles left out get ``DEFAULT_PLUGINS[role]`` with its default parameters. An optional table
``[source]`` names the reader (``format``) and its options (``topic``, ``odom_topic``, CARMEN
``odometry``, ...), checked against the readers' ``Params``.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

from pydantic import BaseModel, ConfigDict, Field, SerializeAsAny

from slamrt.chart.loader import resolve_chart
from slamrt.components.roles import ROLES
from slamrt.config.types import run_settings
from slamrt.errors import ChartError, ConfigError

#: The plugin each role gets when a config does not name one. Edit one line to change a default.
DEFAULT_PLUGINS: dict[str, str] = {
    "preprocessor": "default",
    "initializer": "points",
    "tracker": "auto",  # kiss_icp on 2D data, gicp (small_gicp GICP) on 3D
    "map_merger": "local_maps",
    "loop_detector": "auto",  # grid2d on 2D data, map_closures on 3D
    "loop_validator": "auto",  # consensus on 2D data, consensus3d on 3D
    "relocalizer": "auto",  # global2d on 2D data, map_closures on 3D
    "global_optimizer": "posegraph",
    "map_repair": "pool_removal",
    "map_store": "folder",
}

#: The roles of loop closing and relocalization; ``fake`` switches each of them off.
LOOP_ROLES: tuple[str, ...] = ("loop_detector", "loop_validator", "relocalizer")

#: A config (TOML) with loop closing and relocalization off: tracking and mapping only.
TRACKING_ONLY_TOML: str = "".join(f'[components.{role}]\nplugin = "fake"\n' for role in LOOP_ROLES)

#: The chart used when a config does not name one.
DEFAULT_CHART = "slam"


class ComponentConfig(BaseModel):
    """The plugin chosen for one role and its validated parameters."""

    model_config = ConfigDict(extra="forbid", frozen=True)

    plugin: str = Field(description="Name of the plugin: its entry point in group slamrt.<role>.")
    params: SerializeAsAny[BaseModel] = Field(
        description="The plugin's parameters, an instance of the plugin's own Params model."
    )


def _role_field(role: str) -> Any:
    return Field(description=f"The {role} plugin (group slamrt.{role}) and its parameters.")


class ComponentsConfig(BaseModel):
    """One plugin per role."""

    model_config = ConfigDict(extra="forbid", frozen=True)

    preprocessor: ComponentConfig = _role_field("preprocessor")
    initializer: ComponentConfig = _role_field("initializer")
    tracker: ComponentConfig = _role_field("tracker")
    map_merger: ComponentConfig = _role_field("map_merger")
    loop_detector: ComponentConfig = _role_field("loop_detector")
    loop_validator: ComponentConfig = _role_field("loop_validator")
    relocalizer: ComponentConfig = _role_field("relocalizer")
    global_optimizer: ComponentConfig = _role_field("global_optimizer")
    map_repair: ComponentConfig = _role_field("map_repair")
    map_store: ComponentConfig = _role_field("map_store")


if tuple(ComponentsConfig.model_fields) != ROLES:  # pragma: no cover - a guard for editors
    raise RuntimeError("ComponentsConfig needs one field per role, in the order of ROLES")


class SourceConfig(BaseModel):
    """The table ``[source]``: the reader (``format``, default sniffed from the data) and the
    reader's own options (its ``Params``, e.g. ``topic``, ``odom_topic``, ``odometry``)."""

    model_config = ConfigDict(extra="forbid", frozen=True)

    format: str | None = Field(None, description="Reader name (default: sniffed from the data).")
    options: dict[str, Any] = Field(
        default_factory=dict, description="The reader's options, validated by its Params."
    )

    @classmethod
    def from_table(cls, table: Any) -> SourceConfig:
        """The ``[source]`` table validated against the readers' ``Params``.

        Raises:
            ReaderOptionError: not a table, an unknown reader or option (with a did-you-mean),
                or a bad value; ``key`` names it.
        """
        from slamrt.io.sources import ReaderOptionError, check_reader_options

        if not isinstance(table, dict):
            raise ReaderOptionError((), "must be a table of reader options")
        options = {k: v for k, v in table.items() if k != "format"}
        fmt = table.get("format")
        if fmt is not None and not isinstance(fmt, str):
            raise ReaderOptionError(("format",), f"must be a reader name, not {fmt!r}")
        return cls(format=fmt, options=check_reader_options(fmt, options))

    def to_table(self) -> dict[str, Any]:
        """The TOML table (None values left out)."""
        fmt = {"format": self.format} if self.format else {}
        return {**fmt, **{k: v for k, v in self.options.items() if v is not None}}


class SlamrtConfig(BaseModel):
    """A resolved run configuration: every role has a plugin and complete parameters.

    Build one with ``slamrt.config.load_config`` or ``default_config``, not by hand.
    """

    model_config = ConfigDict(extra="forbid", frozen=True)

    chart: str = Field(
        DEFAULT_CHART,
        description=(
            "The chart: the name of a shipped chart (slam, or a baseline such as "
            "baselines/orbslam2) or the path of a .scxml file (relative to the config file)."
        ),
    )
    components: ComponentsConfig = Field(
        description="The plugin of each role, from the tables [components.<role>]."
    )

    source: SourceConfig = Field(
        default_factory=SourceConfig,
        description="The reader and its options: the table [source] and run --topic/--odom-topic.",
    )

    def component(self, role: str) -> ComponentConfig:
        """The plugin choice of ``role``."""
        return getattr(self.components, role)

    def component_choices(self) -> dict[str, tuple[str, BaseModel]]:
        """role -> (plugin name, params), as ``ComponentSet.create`` takes them."""
        return {role: (c.plugin, c.params) for role, c in self.components}

    def chart_path(self) -> Path:
        """The chart file: a shipped chart's file, or the configured path."""
        try:
            return resolve_chart(self.chart)
        except ChartError as exc:
            raise ConfigError(f"chart: {exc.message}") from exc

    def unset_keys(self) -> list[str]:
        """The dotted keys (``components.<role>.<param>...``) whose value is None."""
        keys: list[str] = []
        for role, choice in self.components:
            data = choice.params.model_dump(mode="json", by_alias=True)
            keys.extend(_none_keys(data, f"components.{role}"))
        return keys

    def run_settings(self) -> dict[str, Any]:
        """``components.<role>.<name>`` -> value of every role's run settings: the fields the
        run sets and a config may not (:func:`slamrt.config.types.run_settings`)."""
        found: dict[str, Any] = {}
        for role, choice in self.components:
            for name in run_settings(type(choice.params)):
                found[f"components.{role}.{name}"] = getattr(choice.params, name)
        return found

    def to_toml_dict(self) -> dict[str, Any]:
        """The config as plain TOML data: all parameters filled in, None values and run
        settings left out."""
        components = {}
        for role, choice in self.components:
            params = choice.params.model_dump(mode="json", by_alias=True, exclude_none=True)
            components[role] = {"plugin": choice.plugin, **params}
        source = {"source": self.source.to_table()} if self.source.to_table() else {}
        return {"chart": self.chart, "components": components, **source}


def _none_keys(data: dict[str, Any], prefix: str) -> list[str]:
    """The dotted keys under ``prefix`` of the None values in the nested tables of ``data``."""
    keys: list[str] = []
    for key, value in data.items():
        if value is None:
            keys.append(f"{prefix}.{key}")
        elif isinstance(value, dict):
            keys.extend(_none_keys(value, f"{prefix}.{key}"))
    return keys
