"""The README's Python examples run as written (from the repository root, as it says)."""

import os
import re

import pytest

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def _blocks() -> list[str]:
    with open(os.path.join(ROOT, "README.md")) as handle:
        return re.findall(r"```python\n(.*?)```", handle.read(), re.S)


def test_the_readme_has_its_two_examples():
    blocks = _blocks()
    assert len(blocks) == 2, "the quickstart and the CARMEN tour"
    assert "sim.simulate_laser_tour" in blocks[0]
    assert "load_carmen" in blocks[1]


@pytest.mark.slow
@pytest.mark.parametrize("index", [0, 1], ids=["quickstart", "carmen"])
def test_readme_example_runs(index, monkeypatch, capsys, request):
    code = _blocks()[index]
    if "../shared/data" in code:
        request.getfixturevalue("data_dir")  # skips, or fails under CI=true, without it
    monkeypatch.chdir(ROOT)
    namespace: dict = {}
    exec(compile(code, f"README.md example {index}", "exec"), namespace)
    if index == 0:
        printed = capsys.readouterr().out
        rmse = float(re.search(r"tracking RMSE \(m\): ([0-9.]+)", printed).group(1))
        assert rmse < 0.3, printed  # tracking from the known start stays on the robot
        assert 0.0 < float(namespace["fitted"].params.sigma) < 0.2
    else:
        mean = namespace["infos"].mean
        assert mean.shape == namespace["log"].poses.shape
