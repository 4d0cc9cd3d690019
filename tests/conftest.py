"""Test session settings shared by every test module."""

import os

import jax
import pytest

# `make test`'s --dist loadfile, with a crashed worker's test rerun (see _crash_reruns).
from _crash_reruns import pytest_xdist_make_scheduler  # noqa: F401

import experiments  # noqa: F401  (XLA's CPU scheduler flag, before JAX starts its backend)

jax.config.update("jax_numpy_rank_promotion", "raise")

# JAX's persistent compilation cache is off by default. With this jax (0.10.2) on CPU,
# XLA now and then crashes a test process (a segmentation fault, or an abort) while it
# compiles, and also while it writes or reads a cached executable. `make test` runs a
# test whose worker crashed again in a fresh worker; without the cache that rerun cannot
# meet the same bad entry twice. `JAXLOC_TEST_CACHE=DIR` turns the cache on for a run
# (programs that take at least 0.1 s to compile are kept in DIR); the environment
# variables reach the experiments that tests start as subprocesses.
if os.environ.get("JAXLOC_TEST_CACHE"):
    os.environ["JAX_COMPILATION_CACHE_DIR"] = os.path.abspath(os.environ["JAXLOC_TEST_CACHE"])
    os.environ.setdefault("JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS", "0.1")
    jax.config.update("jax_compilation_cache_dir", os.environ["JAX_COMPILATION_CACHE_DIR"])
    jax.config.update(
        "jax_persistent_cache_min_compile_time_secs",
        float(os.environ["JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS"]),
    )
else:
    os.environ.pop("JAX_COMPILATION_CACHE_DIR", None)
    jax.config.update("jax_enable_compilation_cache", False)

DATA = os.path.join(os.path.dirname(__file__), "..", "..", "shared", "data")
DATA = os.path.abspath(DATA)


def require_data(path: str, what: str) -> str:
    """``path`` if it exists; otherwise skip the test, or fail it under ``CI=true``.

    A checkout without the recorded datasets runs the rest of the suite; a CI job
    (``CI=true``, as GitHub Actions and most CI services set it) has them, so a missing
    folder there is a broken job, not a reason to pass quietly.
    """
    if os.path.exists(path):
        return path
    message = f"{what} is not available ({path})"
    if os.environ.get("CI", "").strip().lower() in ("true", "1"):
        pytest.fail(f"{message}, and CI=true requires it", pytrace=False)
    pytest.skip(message)


@pytest.fixture(scope="session")
def data_dir():
    """The shared, read-only datasets (``../shared/data``); see :func:`require_data`."""
    return require_data(DATA, "../shared/data")


@pytest.fixture(scope="session")
def data_subdir(data_dir):
    """``data_subdir("ble_uca_aoa")``: that folder of ``../shared/data`` (as :func:`data_dir`)."""
    return lambda name: require_data(os.path.join(data_dir, name), f"../shared/data/{name}")


def _markdown_rows(text: str) -> list[dict]:
    """The rows of the first markdown table in ``text``, as ``{header: cell}`` dicts."""
    lines = text.splitlines()
    start = next(i for i, line in enumerate(lines) if line.startswith("|"))
    end = next((i for i in range(start, len(lines)) if not lines[i].startswith("|")), len(lines))
    cells = ([cell.strip() for cell in line.strip("|").split("|")] for line in lines[start:end])
    header, *rows = cells
    assert set("".join(rows[0])) <= set("-:"), "no header rule under the first row"
    return [dict(zip(header, row, strict=True)) for row in rows[1:]]


@pytest.fixture(scope="session")
def markdown_rows():
    """``markdown_rows(text)``: the first markdown table of ``text`` as a list of dicts."""
    return _markdown_rows
