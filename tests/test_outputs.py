"""What a run leaves behind: the printed summary, warnings in metrics.json, the output
files' permissions, no folder after a failure, no jax backend line in the log."""

import dataclasses
import json
import logging
import os
import stat
import subprocess
import sys
import warnings

import numpy as np
import pytest

from experiments import run
from experiments.common import Outputs
from experiments.config import EXPERIMENTS, ConfigError, compose_config
from jaxloc import io

ROOT = os.path.join(os.path.dirname(__file__), "..")

RESULT = {
    "experiment": "demo",
    "seed": 3,
    "position_rmse_m": 0.0634064,
    "log_evidence": 15657.916,
    "steps": 910,
    "recovered": False,
    "median_steps_to_converge": None,
    "dataset": "intel",
    "note": "x" * 50,
    "corridor_rmse_m": {"laser": 0.04345034, "odometry": 0.0876673},
    "global": {"success_rate": 0.5, "per_seed": [1, 2]},
    "per_seed_m": [0.1, 0.2],
    "total_time_s": 20.1673,
    "compile_time_s": 4.7728,
    "wall_time_s": 3.804,
    "warnings": ["a.tum: the 2 timestamps are all zero; wrote the pose index 0..1 instead"],
}

SUMMARY = """\
jaxloc experiment 'demo', seed 3 -> outputs/demo/run
  corridor_rmse_m.laser     0.04345
  corridor_rmse_m.odometry  0.08767
  dataset                   intel
  log_evidence              1.566e+04
  median_steps_to_converge  null
  note                      xxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxx...
  position_rmse_m           0.06341
  recovered                 false
  steps                     910
  time_s                    total 20.17, compile 4.773, wall 3.804
  warnings                  1 (listed in metrics.json)
  full results: outputs/demo/run/metrics.json (also: global, 1 list)"""


def test_summary_is_rounded_aligned_and_points_to_metrics(capsys):
    assert "\n".join(run.summary_lines("demo", RESULT, "outputs/demo/run")) == SUMMARY
    run.print_summary("demo", RESULT, "outputs/demo/run")
    assert capsys.readouterr().out == "\n" + SUMMARY + "\n"


def test_summary_of_a_large_result_fits_one_screen():
    result = {f"value_{i:02d}": i / 7 for i in range(23)}
    result |= {f"stage_{name}_time_s": 1.5 for name in "abcdefghij"}
    result |= {f"section_{name}": {"a": 1, "b": [2]} for name in "abcdefghijklmn"}
    lines = run.summary_lines("big", result, "outputs/big/run")
    assert len(lines) + 1 <= 25 and max(map(len, lines)) <= run.SUMMARY_WIDTH
    assert lines[17:] == [
        "  value_16  2.286",
        "  value_17  2.429",
        "  time_s    stage_a 1.5, stage_b 1.5, stage_c 1.5, stage_d 1.5, stage_e 1.5,",
        "            stage_f 1.5, stage_g 1.5, stage_h 1.5, stage_i 1.5, stage_j 1.5",
        "  full results: outputs/big/run/metrics.json (also: 14 sections, 5 more values)",
    ]


def test_outputs_record_user_warnings_by_their_run_folder_names(tmp_path):
    out = Outputs(str(tmp_path))
    zeros = np.zeros(2), np.zeros((2, 3))
    with pytest.warns(UserWarning) as shown, out.recording_warnings() as recorded:
        io.write_tum(out.path("truth.tum"), *zeros)
        io.write_tum(out.path("truth.tum"), *zeros)  # the same message is kept once
        warnings.warn("a plain user warning", UserWarning, stacklevel=1)
        warnings.warn("not a user warning", DeprecationWarning, stacklevel=1)
    message = "the 2 timestamps are all zero; wrote the pose index 0..1 instead"
    assert recorded is out.warnings
    assert out.warnings == [f"truth.tum: {message}", "a plain user warning"]
    assert str(shown[0].message) == f"{tmp_path / 'truth.tum'}: {message}"
    assert shown[0].category is io.TimestampWarning


@pytest.fixture
def fake_experiment(monkeypatch):
    """``experiment=carmen`` with its runner replaced by ``runner`` (no data, no jax)."""

    def use(runner):
        replaced = dataclasses.replace(EXPERIMENTS["carmen"], runner=runner)
        monkeypatch.setitem(EXPERIMENTS, "carmen", replaced)
        return compose_config(["experiment=carmen"])

    return use


def hydra_files(run_dir):
    os.makedirs(run_dir / ".hydra")
    (run_dir / ".hydra" / "config.yaml").write_text("seed: 0\n")
    (run_dir / "run.log").write_text("")


def test_run_writes_warnings_and_files_with_the_same_permissions(tmp_path, fake_experiment):
    def runner(cfg, out):
        io.write_tum(out.path("stamped.tum"), np.array([0.0, 1.0]), np.zeros((2, 3)))
        io.write_tum(out.path("unstamped.tum"), np.zeros(2), np.zeros((2, 3)))
        return {"value": 1.0}

    cfg = fake_experiment(runner)
    with pytest.warns(io.TimestampWarning):
        result = run.run_experiment(cfg, str(tmp_path))
    metrics = json.loads((tmp_path / "metrics.json").read_text())
    assert metrics == result
    assert metrics["warnings"] == [
        "unstamped.tum: the 2 timestamps are all zero; wrote the pose index 0..1 instead"
    ]
    modes = {name: stat.S_IMODE(os.stat(tmp_path / name).st_mode) for name in os.listdir(tmp_path)}
    assert set(modes) == {"config.yaml", "metrics.json", "stamped.tum", "unstamped.tum"}
    assert len(set(modes.values())) == 1, modes

    quiet = run.run_experiment(fake_experiment(lambda cfg, out: {"value": 1.0}), str(tmp_path))
    assert "warnings" not in quiet
    assert "warnings" not in json.loads((tmp_path / "metrics.json").read_text())


def test_failed_run_removes_a_folder_holding_only_hydras_files(tmp_path, fake_experiment):
    def runner(cfg, out):
        with open(out.path("partial.png"), "w") as handle:
            handle.write("x")
        raise ConfigError("experiment.thing must be >= 1, got 0")

    cfg = fake_experiment(runner)
    hydra_files(tmp_path / "failed")
    with pytest.raises(ConfigError, match="thing"):
        run.run_experiment(cfg, str(tmp_path / "failed"))
    assert not (tmp_path / "failed").exists()

    # A folder holding anything else (an earlier run's outputs) is kept, without the
    # failed run's files.
    hydra_files(tmp_path / "kept")
    (tmp_path / "kept" / "metrics.json").write_text("{}")
    with pytest.raises(ConfigError):
        run.run_experiment(cfg, str(tmp_path / "kept"))
    assert sorted(os.listdir(tmp_path / "kept")) == [".hydra", "metrics.json", "run.log"]


def test_jax_backend_line_is_not_logged():
    # jax logs "Unable to initialize backend 'tpu'" at INFO, the level hydra gives the root.
    root, backend = logging.getLogger(), logging.getLogger("jax._src.xla_bridge")
    level = root.level
    root.setLevel(logging.INFO)
    try:
        assert not backend.isEnabledFor(logging.INFO)
        assert backend.isEnabledFor(logging.WARNING)
    finally:
        root.setLevel(level)


@pytest.mark.slow
def test_command_line_failure_leaves_no_folder(tmp_path):
    run_dir = tmp_path / "run"
    command = [sys.executable, "-m", "experiments.run", "experiment=carmen"]
    command += [f"data_root={tmp_path / 'nowhere'}", f"hydra.run.dir={run_dir}"]
    done = subprocess.run(command, cwd=ROOT, capture_output=True, text=True, timeout=300)
    assert done.returncode == 1
    assert done.stderr.strip().splitlines()[-1].startswith("jaxloc: error: data_root")
    assert not run_dir.exists()


@pytest.fixture
def figures(monkeypatch):
    """The figures the plotting functions would save, kept open to be inspected."""
    import matplotlib.pyplot as plt

    from jaxloc import plotting

    saved = []
    monkeypatch.setattr(plotting, "save_figure", lambda fig, path: saved.append(fig))
    yield plotting, saved
    for fig in saved:
        plt.close(fig)


def legend_texts(ax):
    return [text.get_text() for text in ax.get_legend().get_texts()]


def test_figures_of_the_default_run_label_seeds_and_thresholds(figures):
    from matplotlib.colors import to_hex

    from jaxloc import maps

    plotting, saved = figures
    grid = maps.OccupancyGrid.create(np.zeros((40, 60), np.int8), 0.1)
    steps = np.arange(30.0)
    truth = np.stack([1.0 + 0.1 * steps, np.full(30, 2.0), np.zeros(30)], axis=1)
    seeds = np.stack([truth + 0.5, truth - 0.01])
    errors = np.abs(seeds[:, :, 0] - truth[:, 0])
    labels = ["seed 0", "seed 1"]

    plotting.plot_errors(
        errors, np.zeros((2, 30)), "e.png", labels=labels, position_threshold=0.5,
        heading_threshold=10.0, threshold_label="success within",
    )  # fmt: skip
    position, heading = saved[-1].axes
    assert position.get_yscale() == "log" and heading.get_yscale() == "linear"
    assert legend_texts(position) == ["seed 0", "seed 1", "success within 0.5 m"]
    assert legend_texts(heading) == ["success within 10 deg"]
    first, second = position.lines[:2]
    assert to_hex(first.get_color()) != to_hex(second.get_color())
    assert first.get_linestyle() != second.get_linestyle()

    snapshots = [(10, truth[9] + np.zeros((50, 3)), np.zeros(50)), (20, truth[19:20], [0.0])]
    plotting.plot_trajectories(grid, "t.png", truth=truth, estimates=seeds, labels=labels)
    assert legend_texts(saved[-1].axes[0]) == ["reference", "seed 0", "seed 1"]
    plotting.plot_trajectories(grid, "t.png", truth=truth, estimates=truth, snapshots=snapshots)
    main, *zooms = saved[-1].axes
    assert legend_texts(main) == ["particles t=10", "particles t=20", "reference", "estimate"]
    assert [zoom.get_title() for zoom in zooms] == ["t=10: spread 0 cm", "t=20: spread 0 cm"]
    assert zooms[0].get_xlim() == pytest.approx((truth[9, 0] - 0.25, truth[9, 0] + 0.25))

    runs = {"with recovery": (truth, np.ones(30), 4), "without recovery": (seeds[0], None, -1)}
    plotting.plot_kidnapping(grid, "k.png", truth, runs, truth[15], threshold=0.5)
    ax_map, ax_error, ax_injected = saved[-1].axes
    assert ax_error.get_yscale() == "log"
    assert legend_texts(ax_error) == [
        "with recovery: recovered at step 4",
        "without recovery: not recovered",
        "0.5 m",
    ]
    assert legend_texts(ax_injected) == ["with recovery"]
