"""Reporting a calibration: the readable parameter values of several models side by side."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

__all__ = ["parameter_values"]


def parameter_values(models: Mapping[str, Any], names: Sequence[str]) -> dict[str, Any]:
    """The parameters ``names`` of each model of ``models`` (``{label: model}``, e.g. the
    start and the learned model of a fit), keyed ``{label}_{name}``, name by name.

    A name is an attribute or property of the models (``temperature``, not the stored
    ``log_temperature``); its value becomes a Python float (a scalar) or a nested list
    (an array), ready for JSON.

    Example:
        >>> from jaxloc.sensors import AppearanceModel
        >>> start = AppearanceModel.create(temperature=0.1, k=3, segments=6)
        >>> learned = AppearanceModel.create(temperature=0.2, k=3, segments=6)
        >>> values = parameter_values({"start": start, "learned": learned}, ["temperature"])
        >>> {label: round(value, 4) for label, value in values.items()}
        {'start_temperature': 0.1, 'learned_temperature': 0.2}

    Raises:
        ValueError: ``names`` a single string, or a name that a model does not have.
    """
    if isinstance(names, str):
        raise ValueError(f"names must be a sequence of names, got the string {names!r}")
    for label, model in models.items():
        missing = [name for name in names if not hasattr(model, name)]
        if missing:
            kind = type(model).__name__
            raise ValueError(f"names {missing} are not parameters of {label!r} ({kind})")
    return {
        f"{label}_{name}": np.asarray(getattr(model, name)).tolist()
        for name in names
        for label, model in models.items()
    }
