"""Test session settings shared by every test module."""

import os

import jax
import pytest

jax.config.update("jax_numpy_rank_promotion", "raise")

# Compiled programs are cached on disk for the test run (and later runs in this checkout;
# a fresh clone starts empty): the two xdist workers compile many of the same programs
# (session fixtures, shared jitted helpers), and each compile is paid once. The cache
# holds exact executables, so results are unchanged. The environment variable reaches
# the experiments that tests start as subprocesses.
_CACHE = os.path.abspath(os.path.join(os.path.dirname(__file__), "..", ".jax_cache"))
os.environ.setdefault("JAX_COMPILATION_CACHE_DIR", _CACHE)
os.environ.setdefault("JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS", "0.1")
jax.config.update("jax_compilation_cache_dir", os.environ["JAX_COMPILATION_CACHE_DIR"])
jax.config.update(
    "jax_persistent_cache_min_compile_time_secs",
    float(os.environ["JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS"]),
)

DATA = os.path.join(os.path.dirname(__file__), "..", "..", "shared", "data")
DATA = os.path.abspath(DATA)


@pytest.fixture(scope="session")
def data_dir():
    """The shared, read-only datasets (``../shared/data``); tests skip if absent."""
    if not os.path.isdir(DATA):
        pytest.skip("../shared/data is not available")
    return DATA
