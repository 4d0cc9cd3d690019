"""`make test`'s rerun of crashed workers: a test whose worker dies (a segmentation fault,
as XLA's compiler now and then causes) runs again in a fresh worker, while a test that
fails an assertion is reported failed, not rerun."""

import os
import re
import subprocess
import sys

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))

CRASHING = """
import ctypes
import os

def test_crashes_once():
    flag = os.path.join(os.environ["CRASH_FLAG_DIR"], "crashed")
    if not os.path.exists(flag):
        open(flag, "w").close()
        ctypes.string_at(0)  # a segmentation fault

def test_fails():
    assert 1 == 2
"""


def _makefile_rerun_options() -> list[str]:
    with open(os.path.join(ROOT, "Makefile")) as f:
        text = f.read().replace("\\\n", " ")
    line = next(line for line in text.splitlines() if "-m pytest tests" in line)
    reruns = re.search(r"--reruns (\d+)", line).group(1)
    only = re.search(r'--only-rerun "([^"]+)"', line).group(1)
    return ["--reruns", reruns, "--only-rerun", only]


def test_a_crashed_test_is_rerun_and_a_failed_one_is_not(tmp_path):
    (tmp_path / "test_crash.py").write_text(CRASHING)
    (tmp_path / "pytest.ini").write_text("[pytest]\n")
    env = dict(os.environ, CRASH_FLAG_DIR=str(tmp_path))
    command = [sys.executable, "-m", "pytest", "-q", "-p", "no:cacheprovider", "-n", "1"]
    result = subprocess.run(
        [*command, *_makefile_rerun_options(), "test_crash.py"],
        cwd=tmp_path,
        env=env,
        capture_output=True,
        text=True,
        timeout=300,
    )
    summary = result.stdout.strip().splitlines()[-1]
    assert "1 failed, 1 passed, 1 rerun" in summary, result.stdout[-2000:]
    assert "FAILED test_crash.py::test_fails" in result.stdout
