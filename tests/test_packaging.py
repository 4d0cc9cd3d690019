"""The wheel is the library alone, and it imports with only its core dependencies.

One test, run once per session (on one xdist worker): it builds the wheel from a copy of
the checkout, installs it into a fresh virtual environment with its core dependencies at
the versions in ``.ci/constraints.txt`` and imports every module of ``jaxloc`` but
``jaxloc.plotting`` there. The wheels it needs are kept in a wheelhouse
(``~/.cache/jaxloc/wheelhouse``) and fetched from the package index only when one is
missing, so later runs stay offline. Deselect it with ``-m "not packaging"``.
"""

from __future__ import annotations

import json
import os
import pathlib
import re
import shutil
import subprocess
import sys
import tomllib
import zipfile

import pytest

ROOT = pathlib.Path(__file__).resolve().parents[1]
CONSTRAINTS = ROOT / ".ci" / "constraints.txt"
WHEELHOUSE = pathlib.Path(os.environ.get("XDG_CACHE_HOME", pathlib.Path.home() / ".cache"))
WHEELHOUSE = WHEELHOUSE / "jaxloc" / "wheelhouse"
PIP = [sys.executable, "-m", "pip"]

# The core dependencies, as pyproject.toml names them (normalised).
CORE = {"jax", "flax", "optax", "numpy", "opencv-python-headless", "jaxtyping", "pyyaml"}
# Modules that only the experiments and their tools may need (SciPy is not one: jax needs it).
NOT_IN_CORE = ("hydra", "omegaconf", "matplotlib", "tqdm", "experiments")

# Run by the fresh environment's interpreter: import every module of the installed
# package except the plotting one, and say which of the modules named in its arguments
# it finds and which distributions are installed.
CHILD = """
import importlib, importlib.metadata, importlib.util, json, pkgutil, sys

import jaxloc

def fail(name):
    importlib.import_module(name)  # raises the package's own import error

names = ["jaxloc"] + [
    m.name for m in pkgutil.walk_packages(jaxloc.__path__, "jaxloc.", onerror=fail)
    if (m.name + ".").split(".")[1] != "plotting"
]
for name in names:
    importlib.import_module(name)
print("RESULT " + json.dumps({
    "file": jaxloc.__file__,
    "modules": names,
    "found": {m: importlib.util.find_spec(m) is not None for m in sys.argv[1:]},
    "installed": {d.metadata["Name"]: d.version for d in importlib.metadata.distributions()},
}))
"""


def _normalise(name: str) -> str:
    return re.sub(r"[-_.]+", "-", name).lower()


def _pinned() -> dict[str, str]:
    pins = {}
    for line in CONSTRAINTS.read_text().splitlines():
        line = line.split("#")[0].strip()
        if line:
            name, version = line.split("==")
            pins[_normalise(name)] = version
    return pins


def _run(command, **kwargs) -> subprocess.CompletedProcess:
    return subprocess.run(command, capture_output=True, text=True, timeout=600, **kwargs)


def _check(command, **kwargs) -> str:
    process = _run(command, **kwargs)
    if process.returncode:
        pytest.fail(f"{' '.join(map(str, command))} failed:\n{process.stdout}\n{process.stderr}")
    return process.stdout


def _pip_from_wheelhouse(command: list, requirements: list[str]) -> None:
    """Run pip ``command`` on the wheelhouse alone; on a miss, fetch ``requirements``."""
    offline = [*PIP, *command, "--no-index", "--find-links", WHEELHOUSE]
    if _run(offline).returncode:
        WHEELHOUSE.mkdir(parents=True, exist_ok=True)
        _check([*PIP, "download", "--quiet", "-c", CONSTRAINTS, "-d", WHEELHOUSE, *requirements])
        _check(offline)


@pytest.mark.slow
@pytest.mark.packaging
def test_wheel_installs_and_imports_with_only_the_core_dependencies(tmp_path):
    # Build from a copy of the checkout, so the build leaves nothing (build/, egg-info)
    # in the working tree and a stale build/ cannot leak into the wheel. experiments/ and
    # configs/ come along so that the test sees it if the wheel picks them up.
    source = tmp_path / "source"
    source.mkdir()
    ignore = shutil.ignore_patterns("__pycache__", "*.pyc")
    for name in ("jaxloc", "experiments", "configs"):
        shutil.copytree(ROOT / name, source / name, ignore=ignore)
    for name in ("pyproject.toml", "README.md"):
        shutil.copy(ROOT / name, source / name)
    backend = tomllib.loads((ROOT / "pyproject.toml").read_text())["build-system"]["requires"]
    build = ["wheel", "--quiet", "--no-deps", "-w", tmp_path / "dist", source]
    _pip_from_wheelhouse(build, backend)
    (wheel,) = (tmp_path / "dist").glob("jaxloc-*.whl")

    with zipfile.ZipFile(wheel) as archive:
        names = archive.namelist()
        (metadata,) = [n for n in names if n.endswith(".dist-info/METADATA")]
        requires = [
            line.split(":", 1)[1].strip()
            for line in archive.read(metadata).decode().splitlines()
            if line.startswith("Requires-Dist:")
        ]
    top = {name.split("/")[0] for name in names}
    assert {t for t in top if not t.endswith(".dist-info")} == {"jaxloc"}, top
    core = [r for r in requires if ";" not in r]  # the others belong to extras
    assert {_normalise(re.match(r"[A-Za-z0-9_.-]+", r).group()) for r in core} == CORE

    # A fresh environment without pip: the test's pip installs into it (`--python`).
    venv = tmp_path / "venv"
    _check([sys.executable, "-m", "venv", "--without-pip", venv])
    python = venv / "bin" / "python"
    install = ["--python", python, "install", "--quiet", "--no-compile", "-c", CONSTRAINTS]
    _pip_from_wheelhouse([*install, wheel], core)

    env = {k: v for k, v in os.environ.items() if not k.startswith("PYTHON")}
    env["JAX_PLATFORMS"] = "cpu"
    out = _check([python, "-c", CHILD, *NOT_IN_CORE], cwd=tmp_path, env=env)
    result = json.loads(out.split("RESULT ", 1)[1])

    assert pathlib.Path(result["file"]).is_relative_to(venv), result["file"]
    assert "jaxloc.filters" in result["modules"] and "jaxloc.maps" in result["modules"]
    assert not any(result["found"].values()), result["found"]
    # Every installed distribution is one of the tested ones, at its tested version.
    installed = {_normalise(n): v for n, v in result["installed"].items()}
    installed.pop("jaxloc")
    pinned = _pinned()
    assert {n: v for n, v in installed.items() if pinned.get(n) != v} == {}
