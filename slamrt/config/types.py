"""The base of every component's ``Params`` model: unknown keys refused, numbers finite and of a
plausible magnitude, so that no config value reaches a native library as inf, nan or 1e308.

A plugin's ``Params`` derives from :class:`ParamsModel` and states each field's physical range
(``gt``/``ge``/``le``) and unit in the field itself; the model adds the limits every number
shares: no inf or nan (``allow_inf_nan=False``), and a magnitude of at most
:data:`MAX_FLOAT` for floats and :data:`MAX_INT` for integers (inside lists and tuples too).

A field declared with ``exclude=True`` is a *run setting* (:func:`run_settings`): the run sets it
(the map store's output folder, from ``-o``), a config file may not (the loader refuses the key,
naming it), and the ``config.toml`` a run writes leaves it out of its tables.
"""

from __future__ import annotations

import math
from typing import Any

from pydantic import BaseModel, ConfigDict, field_validator

#: The largest magnitude of a float parameter: 1e6 (metres, degrees, milliseconds, sigmas...).
MAX_FLOAT = 1e6
#: The largest magnitude of an integer parameter (counts, iterations): 10**6.
MAX_INT = 10**6


def check_magnitude(value: Any) -> Any:
    """``value`` when every number in it (a number, or a list/tuple/dict of them) is finite and
    within :data:`MAX_FLOAT` / :data:`MAX_INT`.

    Raises:
        ValueError: a number is out of those limits.
    """
    if isinstance(value, bool) or value is None or isinstance(value, str):
        return value
    if isinstance(value, int):
        if abs(value) > MAX_INT:
            raise ValueError(f"must be at most {MAX_INT} in magnitude")
    elif isinstance(value, float):
        if not math.isfinite(value):
            raise ValueError("must be a finite number")
        if abs(value) > MAX_FLOAT:
            raise ValueError(f"must be at most {MAX_FLOAT:g} in magnitude")
    elif isinstance(value, list | tuple | set | frozenset):
        for item in value:
            check_magnitude(item)
    elif isinstance(value, dict):
        for item in value.values():
            check_magnitude(item)
    return value


def run_settings(model: type[BaseModel]) -> list[str]:
    """The names of ``model``'s run settings: its fields declared with ``exclude=True``."""
    return [name for name, field in model.model_fields.items() if field.exclude]


class ParamsModel(BaseModel):
    """A component's parameters: unknown keys refused, every number finite and plausible."""

    model_config = ConfigDict(extra="forbid", allow_inf_nan=False)

    @field_validator("*", mode="after")
    @classmethod
    def _plausible_number(cls, value: Any) -> Any:
        return check_magnitude(value)
