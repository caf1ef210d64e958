"""The experiments' configuration: a TOML file shipped with slamrt, and the variant derived from it.

``slamrt/experiments/configs/experiments.toml`` holds the components the experiments run with
(its comments say why each setting is what it is). ``docs/configs/experiments-without-free-space
.toml`` is that configuration with the sensor test's walls-in-free-space check off, written by
:func:`write_derived` (``python -m slamrt.experiments.config_files docs/configs``) and checked
by a test to be what :func:`without_free_space_text` gives.
"""

from __future__ import annotations

import sys
import tomllib
from importlib import resources
from pathlib import Path

import tomli_w

from slamrt.config import SlamrtConfig, parse_config
from slamrt.errors import ConfigError

#: The shipped configuration file of the experiments (package data of slamrt.experiments).
EXPERIMENTS_TOML = "configs/experiments.toml"

#: The derived variant with the walls-in-free-space test off, as named in docs/configs/.
WITHOUT_FREE_SPACE_TOML = "experiments-without-free-space.toml"

_WITHOUT_FREE_SPACE_HEADER = """\
# Derived from slamrt/experiments/configs/experiments.toml (do not edit; rewrite it with
# `python -m slamrt.experiments.config_files docs/configs`): the experiments' components with
# the sensor test's walls-in-free-space check off (global_optimizer.agreement.free_space), as
# in the experiments before it went on. To see what the check does (docs/results.md: the
# kidnap_aliased stress test), give it to an experiment (sweep, kidnap or case-study):
#   slamrt experiment case-study --config docs/configs/experiments-without-free-space.toml

"""


def experiment_config_path() -> Path:
    """Where the shipped ``experiments.toml`` is."""
    return Path(str(resources.files("slamrt.experiments").joinpath(EXPERIMENTS_TOML)))


def experiment_config_text() -> str:
    """The text of the shipped ``experiments.toml``.

    Raises:
        ConfigError: the file is missing from the installation.
    """
    path = experiment_config_path()
    try:
        return path.read_text(encoding="utf-8")
    except OSError as exc:
        raise ConfigError(f"cannot read the experiments' config: {exc}", path=path) from exc


def experiment_config() -> SlamrtConfig:
    """The experiments' components when no config is given (the shipped ``experiments.toml``)."""
    path = experiment_config_path()
    return parse_config(experiment_config_text(), path=path, base_dir=Path.cwd())


def without_free_space_text() -> str:
    """``experiments.toml`` with ``global_optimizer.agreement.free_space`` off, as TOML text."""
    data = tomllib.loads(experiment_config_text())
    agreement = data["components"]["global_optimizer"]["agreement"]
    agreement["free_space"] = False
    return _WITHOUT_FREE_SPACE_HEADER + tomli_w.dumps(data)


def write_derived(folder: str | Path) -> list[Path]:
    """Write the derived config files into ``folder``; returns the paths written."""
    target = Path(folder) / WITHOUT_FREE_SPACE_TOML
    target.write_text(without_free_space_text(), encoding="utf-8")
    return [target]


if __name__ == "__main__":  # pragma: no cover - a maintainer's command
    for written in write_derived(sys.argv[1] if len(sys.argv) > 1 else "docs/configs"):
        sys.stdout.write(f"{written}\n")
