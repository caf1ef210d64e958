"""Summary statistics of an error array, as evo reports them."""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass

import numpy as np

from slamrt.errors import DataError


@dataclass(frozen=True)
class ErrorStats:
    """Statistics of a set of non-negative errors (population std, as numpy and evo use).

    Attributes:
        rmse: root mean square.
        mean: arithmetic mean.
        median: median.
        std: population standard deviation.
        max: largest error.
        min: smallest error.
        count: number of errors.
    """

    rmse: float
    mean: float
    median: float
    std: float
    max: float
    min: float
    count: int

    @classmethod
    def from_errors(cls, errors: np.ndarray) -> ErrorStats:
        """Summarise ``errors``.

        Raises:
            DataError: there are no errors to summarise.
        """
        errors = np.asarray(errors, dtype=float).reshape(-1)
        if errors.size == 0:
            raise DataError("no errors to summarise: no pose pairs were compared")
        return cls(
            rmse=math.sqrt(float(np.mean(errors**2))),
            mean=float(np.mean(errors)),
            median=float(np.median(errors)),
            std=float(np.std(errors)),
            max=float(np.max(errors)),
            min=float(np.min(errors)),
            count=int(errors.size),
        )

    def to_dict(self) -> dict[str, float | int]:
        """The statistics as a plain dict (the ``--json`` output)."""
        return asdict(self)


def mean_or_nan(values: np.ndarray) -> float:
    """Mean of ``values``, or NaN when there are none."""
    return float(np.mean(values)) if len(values) else math.nan


def std_or_nan(values: np.ndarray) -> float:
    """Population std of ``values``, or NaN when there are none."""
    return float(np.std(values)) if len(values) else math.nan
