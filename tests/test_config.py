"""Typed configs: every experiment composes against its schema; range rules, type errors
and unknown keys give one-line errors naming the key; the experiments import no entry point."""

import enum
import os
import pathlib
import subprocess
import sys
from dataclasses import dataclass

import pytest
from omegaconf import MISSING, DictConfig, OmegaConf

import experiments.run  # noqa: F401  (registers every experiment)
from experiments import config as schema
from experiments.config import ConfigError, Rule, check_node, compose_config, rule

ROOT = pathlib.Path(__file__).resolve().parents[1]
NAMES = sorted(schema.EXPERIMENTS)


@pytest.mark.slow
def test_every_experiment_is_registered_and_composes():
    yamls = {p.stem for p in (ROOT / "configs" / "experiment").glob("*.yaml")}
    assert set(NAMES) == yamls
    for name in NAMES:
        cfg = compose_config([f"experiment={name}"])
        assert cfg.experiment.name == name
        typed = schema.EXPERIMENTS[name].schema
        if typed is not None:  # the YAML lists its schema in its defaults
            assert OmegaConf.get_type(cfg.experiment) is typed
        assert OmegaConf.get_type(cfg, "filter") is schema.FilterConfig


def test_overrides_keep_working():
    cfg = compose_config(["experiment=carmen", "dataset=aces", "num_particles=500"])
    assert (cfg.dataset, cfg.num_particles) == ("aces", 500)
    cfg = compose_config(["filter.ess_threshold=0.3", "filter.init_std=[0,0,0]"])
    assert cfg.filter.ess_threshold == 0.3
    assert list(cfg.filter.init_std) == [0.0, 0.0, 0.0]  # typed: floats
    cfg = compose_config(["experiment=wean", "sensor.laser_pose=[0.1,0,0]"])
    assert cfg.sensor.laser_pose[0] == 0.1  # _target_ nodes stay open mappings
    # An experiment without a schema keeps its own top-level keys.
    assert compose_config(["experiment=montecarlo", "runs=8"]).runs == 8


@pytest.mark.parametrize(
    "overrides, message",
    [
        (["num_particles=0"], "num_particles must be >= 1, got 0"),
        (["chunk_size=-2"], "chunk_size must be >= 1, got -2"),
        (["snapshot_every=-1"], "snapshot_every must be >= 0, got -1"),
        (["filter.ess_threshold=1.5"], "filter.ess_threshold must be in (0, 1], got 1.5"),
        (["filter.ess_threshold=0"], "filter.ess_threshold must be in (0, 1], got 0.0"),
        (["filter.init_std=[0.1,0.1]"], "filter.init_std must have 3 entries, got [0.1, 0.1]"),
        (["filter.init_std=[0.1,-1,0.1]"], "filter.init_std[1] must be >= 0, got -1.0"),
        (
            ["experiment=carmen_global", "experiment.num_seeds=0"],
            "experiment.num_seeds must be >= 1, got 0",
        ),
        (
            ["experiment=carmen", "experiment.odometry_dropout=1.0"],
            "experiment.odometry_dropout must be in [0, 1), got 1.0",
        ),
        (
            ["experiment=wean", "experiment.converged_spread_m=-1"],
            "experiment.converged_spread_m must be > 0, got -1.0",
        ),
        (["experiment.dt=nan"], "experiment.dt must be > 0, got nan"),
        # Types, enums and unknown keys: checked by hydra while composing.
        (["num_particles=abc"], "num_particles must be an integer, got 'abc'"),
        (["seed=1.5"], "seed must be an integer, got 1.5"),
        (["progress=maybe"], "progress must be true or false, got 'maybe'"),
        (["experiment.speed=fast"], "experiment.speed must be a number, got 'fast'"),
        (["num_particles=null"], "num_particles must not be null"),
        (
            ["filter.foo=1"],
            "unknown config key 'filter.foo'; known: resampler, ess_threshold, init_std",
        ),
        (
            ["experiment=carmen", "experiment.nope=1"],
            "unknown config key 'experiment.nope'; known: name, odometry_dropout",
        ),
        (
            ["experiment.name=nonsense"],
            "unknown experiment 'nonsense'; known: blaer2002, ble_aoa, calibrate_beam, "
            "calibrate_carmen, carmen, carmen_global, default, gradient_bias, kumar2014, "
            "montecarlo, moore2004, olszewski, scan_matching, schenderlein2007, uwb, wean",
        ),
        (["experiment.name=carmen"], "experiment 'carmen': its section is not typed by"),
    ],
)
def test_bad_values_give_one_line(overrides, message):
    with pytest.raises(ConfigError) as info:
        compose_config(overrides)
    assert str(info.value).startswith(message)
    assert "\n" not in str(info.value)


def test_missing_key_is_required():
    cfg = compose_config()
    cfg.experiment.speed = MISSING  # as if the YAML left it out
    with pytest.raises(ConfigError, match="experiment.speed is required"):
        schema.check_config(cfg)


class Mode(enum.Enum):
    exact = "exact"
    fast = "fast"


@dataclass
class Toy(schema.ExperimentConfig):
    mode: Mode = MISSING
    low: float = rule(ge=0)
    high: float = rule(ge=0)
    weights: list[float] = rule(gt=0, le=1, length=2)

    @staticmethod
    def validate(cfg: DictConfig, path: str) -> None:
        if cfg.low >= cfg.high:
            raise ConfigError(
                f"{schema.key_path(path, 'low')} must be < {schema.key_path(path, 'high')}, "
                f"got {cfg.low} >= {cfg.high}"
            )


def _toy(**values) -> DictConfig:
    base = {"name": "toy", "mode": "fast", "low": 0.0, "high": 1.0, "weights": [0.5, 0.5]}
    return OmegaConf.merge(OmegaConf.structured(Toy), {**base, **values})


def test_rules_enums_and_cross_field_rules_of_a_schema():
    cfg = _toy()
    check_node(cfg, "experiment")
    assert cfg.mode is Mode.fast
    with pytest.raises(ConfigError, match=r"^experiment.low must be < experiment.high, got 2.0"):
        check_node(_toy(low=2.0), "experiment")
    with pytest.raises(ConfigError, match=r"^experiment.weights\[1\] must be in \(0, 1\], got 0.0"):
        check_node(_toy(weights=[0.5, 0.0]), "experiment")
    with pytest.raises(Exception) as info:  # an enum: checked when merged, like composing
        _toy(mode="slow")
    assert schema.config_error_message(info.value) == "mode must be one of exact, fast, got 'slow'"


def test_rule_text():
    assert Rule(ge=1).allowed() == ">= 1"
    assert Rule(gt=0, le=1).allowed() == "in (0, 1]"
    assert Rule(ge=0, lt=0.5).allowed() == "in [0, 0.5)"
    assert Rule(le=3).allowed() == "<= 3"
    assert not Rule(ge=0).holds(float("inf")) and Rule(ge=0).holds(0.0)
    nested = Rule(ge=0, min_length=1, max_length=2)  # lengths: the outer list only
    nested.check([[1.0, 2.0, 3.0], [4.0]], "aps")
    with pytest.raises(ConfigError, match=r"^aps\[1\]\[0\] must be >= 0, got -4.0$"):
        nested.check([[1.0], [-4.0]], "aps")
    with pytest.raises(ConfigError, match=r"^aps must have at most 2 entries, got \[1, 2, 3\]$"):
        nested.check(OmegaConf.create([1, 2, 3]), "aps")
    with pytest.raises(ConfigError, match=r"^aps must have at least 1 entries, got \[\]$"):
        nested.check([], "aps")
    Rule(gt=0).check(None, "optional")  # an Optional field at null passes


def test_registering_a_name_twice_is_refused():
    with pytest.raises(ValueError, match="registered already"):
        schema.register_experiment("default", None, lambda cfg, out: {})
    typed = schema.EXPERIMENTS["default"]
    assert schema.register_experiment("default", None, typed.runner) is typed  # keeps its schema


def test_experiment_modules_do_not_import_the_entry_point():
    for path in (ROOT / "experiments").rglob("*.py"):
        if path.name != "run.py":
            text = path.read_text()
            assert "from experiments.run import" not in text, path
            assert "from experiments import run" not in text, path


@pytest.mark.slow
def test_command_line_error_is_one_line():
    env = dict(os.environ, PYTHONPATH=str(ROOT), JAX_PLATFORMS="cpu")
    done = subprocess.run(
        [sys.executable, "-m", "experiments.run", "num_particles=abc", "hydra.run.dir=unused"],
        cwd=ROOT,
        env=env,
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert done.returncode == 1
    assert done.stderr.strip().splitlines()[-1] == (
        "jaxloc: error: num_particles must be an integer, got 'abc'"
    )


@dataclass
class RootToyExperiment(schema.ExperimentConfig):
    size: int = rule(ge=1)


@dataclass
class RootToyConfig(schema.Config):
    runs: int = rule(ge=1)  # a top-level key of this experiment only
    experiment: RootToyExperiment = MISSING


def test_an_experiment_with_top_level_keys_of_its_own(tmp_path):
    import shutil

    shutil.copytree(ROOT / "configs", tmp_path / "configs")
    (tmp_path / "configs" / "experiment" / "root_toy.yaml").write_text(
        "# @package _global_\n"
        "defaults:\n"
        "  - /schema/root/root_toy@_here_\n"
        "  - _self_\n"
        "runs: 4\n"
        "num_particles: 7\n"
        "experiment:\n"
        "  name: root_toy\n"
        "  size: 3\n"
    )
    schema.register_experiment("root_toy", RootToyExperiment, lambda cfg, out: {}, RootToyConfig)
    try:
        config_dir = str(tmp_path / "configs")
        cfg = compose_config(["experiment=root_toy", "runs=5"], config_dir)
        assert OmegaConf.get_type(cfg) is RootToyConfig
        assert (cfg.runs, cfg.num_particles, cfg.seed, cfg.experiment.size) == (5, 7, 0, 3)
        with pytest.raises(ConfigError, match="^runs must be >= 1, got 0$"):
            compose_config(["experiment=root_toy", "runs=0"], config_dir)
        with pytest.raises(ConfigError, match="^runs must be an integer, got 'x'$"):
            compose_config(["experiment=root_toy", "runs=x"], config_dir)
        with pytest.raises(ConfigError, match="^unknown top-level key 'extra'"):
            compose_config(["experiment=root_toy", "+extra=1"], config_dir)
    finally:
        schema.EXPERIMENTS.pop("root_toy")


def test_cross_field_rules_name_the_key_the_bound_and_the_value():
    from experiments.rules import ConfigError, require, require_at_most

    require(True, "experiment", "x", "anything", 1)
    with pytest.raises(ConfigError, match=r"^experiment\.run\.end_x must be > 2, got 1$"):
        require(False, "experiment", "run.end_x", "> 2", 1)
    require_at_most([0.5, 1.0], 1.0, "experiment", "distances", "width")
    with pytest.raises(
        ConfigError, match=r"^experiment\.distances\[1\] must be <= width = 1, got 1\.5$"
    ):
        require_at_most([0.5, 1.5], 1.0, "experiment", "distances", "width")
