"""The run configuration: TOML files validated into a resolved ``SlamrtConfig``.

- ``model``: the pydantic models and ``DEFAULT_PLUGINS`` (one line per role);
- ``load``: reading and validating a file, with errors that name key path and line;
- ``resolve``: the defaults that depend on the data's dimension, filled in for a run;
- ``write``: writing the config a run used as ``config.toml``;
- ``tomllines``: finding the line of a key in TOML text.
"""

from slamrt.chart.loader import shipped_charts
from slamrt.config.load import default_config, did_you_mean, load_config, parse_config
from slamrt.config.model import (
    DEFAULT_CHART,
    DEFAULT_PLUGINS,
    LOOP_ROLES,
    TRACKING_ONLY_TOML,
    ComponentConfig,
    ComponentsConfig,
    SlamrtConfig,
)
from slamrt.config.resolve import DimensionDefaults, resolve_for_dimension, resolve_params
from slamrt.config.write import CONFIG_FILE_NAME, config_to_toml, write_config

__all__ = [
    "CONFIG_FILE_NAME",
    "DEFAULT_CHART",
    "DEFAULT_PLUGINS",
    "LOOP_ROLES",
    "TRACKING_ONLY_TOML",
    "ComponentConfig",
    "ComponentsConfig",
    "DimensionDefaults",
    "SlamrtConfig",
    "config_to_toml",
    "default_config",
    "did_you_mean",
    "load_config",
    "parse_config",
    "resolve_for_dimension",
    "resolve_params",
    "shipped_charts",
    "write_config",
]
