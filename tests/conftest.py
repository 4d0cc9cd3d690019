"""Test session settings shared by every test module."""

import os

import jax
import pytest

jax.config.update("jax_numpy_rank_promotion", "raise")

DATA = os.path.join(os.path.dirname(__file__), "..", "..", "shared", "data")
DATA = os.path.abspath(DATA)


@pytest.fixture(scope="session")
def data_dir():
    """The shared, read-only datasets (``../shared/data``); tests skip if absent."""
    if not os.path.isdir(DATA):
        pytest.skip("../shared/data is not available")
    return DATA
