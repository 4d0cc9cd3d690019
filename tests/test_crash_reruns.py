"""`make test`'s rerun of crashed workers: a test whose worker dies (a segmentation fault,
as XLA's compiler now and then causes) runs again in a fresh worker, while a test that
fails an assertion is reported failed, not rerun."""

import os
import re
import subprocess
import sys

import pytest

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))

CRASHING = """
import ctypes
import os

def test_before():
    pass

def test_crashes_once():
    flag = os.path.join(os.environ["CRASH_FLAG_DIR"], "crashed")
    if not os.path.exists(flag):
        open(flag, "w").close()
        ctypes.string_at(0)  # a segmentation fault

def test_after():
    pass

def test_fails():
    assert 1 == 2
"""


# The suite's scheduler (tests/_crash_reruns.py), loaded as tests/conftest.py loads it.
CONFTEST = f"""
import sys
sys.path.insert(0, {os.path.join(ROOT, "tests")!r})
from _crash_reruns import pytest_xdist_make_scheduler
"""


def _makefile_options() -> list[str]:
    """The scheduling and rerun options of `make test`'s pytest command."""
    with open(os.path.join(ROOT, "Makefile")) as f:
        text = f.read().replace("\\\n", " ")
    line = next(line for line in text.splitlines() if "-m pytest tests" in line)
    dist = re.search(r"--dist (\w+)", line).group(1)
    reruns = re.search(r"--reruns (\d+)", line).group(1)
    only = re.search(r'--only-rerun "([^"]+)"', line).group(1)
    return ["--dist", dist, "--reruns", reruns, "--only-rerun", only]


@pytest.mark.slow
def test_a_crashed_test_is_rerun_and_a_failed_one_is_not(tmp_path):
    (tmp_path / "test_crash.py").write_text(CRASHING)
    (tmp_path / "pytest.ini").write_text("[pytest]\n")
    (tmp_path / "conftest.py").write_text(CONFTEST)
    env = dict(os.environ, CRASH_FLAG_DIR=str(tmp_path))
    command = [sys.executable, "-m", "pytest", "-q", "-p", "no:cacheprovider", "-n", "1"]
    result = subprocess.run(
        [*command, *_makefile_options(), "test_crash.py"],
        cwd=tmp_path,
        env=env,
        capture_output=True,
        text=True,
        timeout=300,
    )
    summary = result.stdout.strip().splitlines()[-1]
    assert "1 failed, 3 passed, 1 rerun" in summary, result.stdout[-2000:]
    assert "FAILED test_crash.py::test_fails" in result.stdout
