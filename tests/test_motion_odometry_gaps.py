"""jaxloc.motion.drop_increments and last_read_increments against loops over the steps;
an empty log passes through, bad arguments raise one-line errors."""

import numpy as np
import pytest

from jaxloc.motion import drop_increments, last_read_increments


def test_drop_increments_is_seeded_and_marks_the_dropped_steps():
    rng = np.random.default_rng(1)
    increments = rng.normal(size=(300, 3)).astype(np.float32)
    missing = rng.random(300) < 0.1
    new, new_missing, dropped = drop_increments(increments, missing, 0.3, seed=7)
    draws = np.random.default_rng(7).random(300)
    for t in range(300):
        expected = t > 0 and draws[t] < 0.3
        assert dropped[t] == expected
        assert new_missing[t] == (missing[t] or expected)
        np.testing.assert_array_equal(new[t], 0.0 if expected else increments[t])
    assert 60 < dropped.sum() < 120 and new.dtype == np.float32
    assert not np.shares_memory(new, increments)  # the inputs are left alone
    same, _, none = drop_increments(increments, missing, 0.0, seed=7)
    assert not none.any()
    np.testing.assert_array_equal(same, increments)


def test_last_read_increments_holds_the_last_reading():
    rng = np.random.default_rng(2)
    increments = rng.normal(size=(50, 3))
    missing = rng.random(50) < 0.4
    missing[0] = True  # before the first reading: step 0's increment
    guessed = last_read_increments(increments, missing)
    last = 0
    for t in range(50):
        if not missing[t]:
            last = t
        np.testing.assert_array_equal(guessed[t], increments[last])


def test_empty_log_and_bad_arguments():
    empty, none = np.zeros((0, 3)), np.zeros(0, bool)
    for array in (*drop_increments(empty, none, 0.5, seed=0), last_read_increments(empty, none)):
        assert array.shape[0] == 0
    increments, missing = np.ones((5, 3)), np.zeros(5, bool)
    for bad in (-0.1, 1.5, float("nan")):
        with pytest.raises(ValueError, match=r"fraction must be"):
            drop_increments(increments, missing, bad, seed=0)
    for function, args in ((drop_increments, (0.5, 0)), (last_read_increments, ())):
        with pytest.raises(ValueError, match=r"missing must have shape \[T\] with T = 5"):
            function(increments, missing[:4], *args)
        with pytest.raises(ValueError, match=r"increments must be \[T, \.\.\.\], got shape \(\)"):
            function(1.0, missing, *args)
