"""jaxloc.calibration.parameter_values: the readable parameters of several models, keyed
label by name, as the Python numbers and lists of the models' own properties; a name a
model lacks, or one string for the names, raises a one-line error."""

import numpy as np
import pytest

from jaxloc.calibration import parameter_values
from jaxloc.sensors import AppearanceModel


def test_values_are_the_models_properties_name_by_name():
    start = AppearanceModel.create(temperature=0.1, k=3, segments=6)
    learned = AppearanceModel.create(0.25, 3, 6, segment_weights=[3.0, 2.0, 1.0])
    values = parameter_values(
        {"hand_set": start, "learned": learned}, ["temperature", "segment_weights"]
    )
    assert list(values) == [
        "hand_set_temperature",
        "learned_temperature",
        "hand_set_segment_weights",
        "learned_segment_weights",
    ]
    assert values["learned_temperature"] == float(learned.temperature)
    assert type(values["hand_set_temperature"]) is float
    assert values["learned_segment_weights"] == np.asarray(learned.segment_weights).tolist()
    np.testing.assert_allclose(values["learned_segment_weights"], [1.5, 1.0, 0.5], rtol=1e-6)
    np.testing.assert_allclose(values["hand_set_segment_weights"], [1.0, 1.0, 1.0], rtol=1e-6)


def test_a_missing_name_or_a_string_raises_one_line():
    start = AppearanceModel.create(temperature=0.1, k=3, segments=6)
    with pytest.raises(ValueError, match=r"names \['log_tau'\] are not parameters of 'start' "):
        parameter_values({"start": start}, ["temperature", "log_tau"])
    with pytest.raises(ValueError, match=r"names must be a sequence of names, got the string"):
        parameter_values({"start": start}, "temperature")
