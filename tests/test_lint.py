"""Undefined names anywhere in the code (ruff F821), which pyproject's lint config has to
ignore because jaxtyping shape strings such as ``Float[Array, "N 3"]`` look like them.

The shape-dimension names (one to three capital letters) are skipped; any other
undefined name is a bug that only shows when that line runs (one did, in a benchmark).
"""

import os
import re
import subprocess
import sys

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def test_no_undefined_names():
    result = subprocess.run(
        [
            sys.executable,
            "-m",
            "ruff",
            "check",
            "--select",
            "F821",
            "--output-format",
            "concise",
            "--no-cache",
            "jaxloc",
            "experiments",
            "tests",
        ],
        cwd=ROOT,
        capture_output=True,
        text=True,
        check=False,
    )
    lines = [line for line in result.stdout.splitlines() if "F821" in line]
    real = [line for line in lines if not re.search(r"Undefined name `[A-Z]{1,3}`", line)]
    assert lines or result.returncode == 0, result.stderr
    assert real == [], "\n".join(real)
