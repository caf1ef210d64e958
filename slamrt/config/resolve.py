"""Filling in the defaults that depend on the data: a config resolved for 2D or 3D data.

Some plugin parameters default to None, meaning "the value for the dimension of the data" (a
2D laser or a 3D lidar), e.g. the tracker's voxel size. A parameter model that has such
defaults implements :class:`DimensionDefaults`: ``for_dimension(dimension)`` returns a copy with
those values filled in, exactly as the component fills them in. :func:`resolve_for_dimension`
applies it to every role's parameters (nested models included), so that the config a run
writes holds the values that ran.
"""

from __future__ import annotations

from typing import Protocol, runtime_checkable

from pydantic import BaseModel

from slamrt.config.model import ComponentConfig, ComponentsConfig, SlamrtConfig


@runtime_checkable
class DimensionDefaults(Protocol):
    """A parameter model whose None defaults are chosen by the dimension of the data."""

    def for_dimension(self, dimension: int) -> BaseModel:
        """A copy with every dimension-dependent default filled in for ``dimension`` (2 or 3)."""
        ...


def resolve_params(params: BaseModel, dimension: int) -> BaseModel:
    """``params`` with the dimension-dependent defaults of it and its nested models filled in."""
    nested = {}
    for name in type(params).model_fields:
        value = getattr(params, name)
        if isinstance(value, BaseModel):
            resolved = resolve_params(value, dimension)
            if resolved is not value:
                nested[name] = resolved
    if nested:
        params = params.model_copy(update=nested)
    if isinstance(params, DimensionDefaults):
        return params.for_dimension(dimension)
    return params


def resolve_for_dimension(config: SlamrtConfig, dimension: int) -> SlamrtConfig:
    """The config with every role's dimension-dependent defaults filled in for ``dimension``."""
    choices = {
        role: ComponentConfig(plugin=choice.plugin, params=resolve_params(choice.params, dimension))
        for role, choice in config.components
    }
    return config.model_copy(update={"components": ComponentsConfig(**choices)})
