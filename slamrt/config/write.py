"""Writing the config a run actually used (resolved, every default filled in) as TOML.

Each run writes ``config.toml`` beside its outputs, its dimension-dependent defaults resolved
(:mod:`slamrt.config.resolve`), so that a result can be reproduced with
``slamrt run --config <run>/config.toml``: reading it back gives an equal ``SlamrtConfig``.
"""

from __future__ import annotations

from pathlib import Path

import tomli_w

from slamrt.config.model import SlamrtConfig
from slamrt.errors import ConfigError

CONFIG_FILE_NAME = "config.toml"

_HEADER = (
    "# The slamrt configuration this run used: every role's plugin with all its parameters.\n"
    "# Read it back with: slamrt run --config config.toml\n\n"
)


def config_to_toml(config: SlamrtConfig) -> str:
    """The config as TOML text: all parameters filled in; the keys whose value is None (TOML
    has no null) are listed in a comment at the top, reading the file back gives them None;
    the run settings that were set (output folder, trace, saved atlas) are listed in a comment
    too: a config cannot set them, the next run sets its own."""
    unset = config.unset_keys()
    listed = "".join(f"#   {key}\n" for key in unset)
    note = f"# Unset (None), as read back when left out:\n{listed}\n" if unset else ""
    settings = {key: value for key, value in config.run_settings().items() if value}
    if settings:
        lines = "".join(
            f"#   {key} = {tomli_w.dumps({'v': value}).strip().removeprefix('v = ')}\n"
            for key, value in settings.items()
        )
        note += f"# Set by the run, not read from a config (-o, --atlas):\n{lines}\n"
    return _HEADER + note + tomli_w.dumps(config.to_toml_dict())


def write_config(config: SlamrtConfig, where: str | Path) -> Path:
    """Write ``config`` as TOML; ``where`` is a folder (gets ``config.toml``) or a file path.

    Returns:
        The path written.

    Raises:
        ConfigError: the file cannot be written.
    """
    target = Path(where)
    if target.is_dir() or not target.suffix:
        target = target / CONFIG_FILE_NAME
    try:
        target.parent.mkdir(parents=True, exist_ok=True)
        target.write_text(config_to_toml(config), encoding="utf-8")
    except OSError as exc:
        raise ConfigError(f"cannot write config: {exc.strerror or exc}", path=target) from exc
    return target
