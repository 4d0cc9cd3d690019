"""jaxloc experiments (hydra): ``python -m experiments.run [experiment=NAME] [key=value ...]``.

``experiment=NAME`` picks one of the registered experiments (``default``: a simulated
world; ``carmen``, ``carmen_global``, ``wean``: recorded logs; the paper experiments).
The config is composed from ``configs/`` and checked against the experiments' schemas
(:mod:`experiments.config`); a bad value stops the run with one line such as
``jaxloc: error: num_particles must be >= 1, got 0``. Each run writes ``config.yaml``,
``metrics.json``, TUM trajectories and PNG plots into hydra's run folder, all or
nothing: files are staged and moved into place at the end, ``metrics.json`` last.
"""

from __future__ import annotations

import math
import sys
import time

import hydra
import hydra._internal.utils as hydra_utils
from hydra.core.hydra_config import HydraConfig
from omegaconf import DictConfig, OmegaConf

from experiments import (  # noqa: F401  (imported to register their experiments)
    blaer2002,
    ble_aoa,
    calibrate_carmen,
    calibration,
    kumar2014,
    mcl,
    montecarlo,
    olszewski,
    schenderlein2007,
)
from experiments.common import Outputs
from experiments.config import EXPERIMENTS, ConfigError, check_config, config_error_message

RUNNERS = {name: experiment.runner for name, experiment in EXPERIMENTS.items()}


def print_summary(name: str, result: dict, run_dir: str) -> None:
    print(f"\njaxloc experiment {name!r} -> {run_dir}")
    for key in sorted(result):
        value = result[key]
        if isinstance(value, dict):
            for sub in sorted(value):
                if not isinstance(value[sub], list):
                    print(f"  {key}.{sub:<32} {value[sub]}")
        elif not isinstance(value, list):
            shown = f"{value:.4f}" if isinstance(value, float) else value
            print(f"  {key:<36} {shown}")


@hydra.main(version_base=None, config_path="../configs", config_name="config")
def main(cfg: DictConfig) -> None:
    run_dir = HydraConfig.get().runtime.output_dir
    out = None
    try:
        check_config(cfg)
        out = Outputs(run_dir)
        start = time.perf_counter()
        result = EXPERIMENTS[cfg.experiment.name].runner(cfg, out)
        result["total_time_s"] = time.perf_counter() - start
        result["experiment"] = cfg.experiment.name
        result["seed"] = int(cfg.seed)
        for key, value in list(result.items()):
            if isinstance(value, float) and not math.isfinite(value):
                result[key] = None
        with open(out.path("config.yaml"), "w") as handle:
            handle.write(OmegaConf.to_yaml(cfg, resolve=True))
        out.write_json("metrics.json", result)
        out.commit()
        print_summary(cfg.experiment.name, result, run_dir)
    except ConfigError as error:
        if out is not None:
            out.discard()
        sys.exit(f"jaxloc: error: {error}")
    except Exception as error:
        if out is not None:
            out.discard()
        message = config_error_message(error)  # e.g. reading a key the config lacks
        if message is not None:
            sys.exit(f"jaxloc: error: {message}")
        raise
    except BaseException:
        if out is not None:
            out.discard()
        raise


def _one_line_config_errors(run_and_report):
    """Hydra prints a composition error (a type that does not match a schema, an
    unknown key) over several lines; this reports it as ``jaxloc: error: ...``."""

    def report(func):
        def composed():
            try:
                return func()
            except Exception as error:
                message = config_error_message(error)
                if message is None:
                    raise
                sys.exit(f"jaxloc: error: {message}")

        return run_and_report(composed)

    return report


if __name__ == "__main__":
    hydra_utils.run_and_report = _one_line_config_errors(hydra_utils.run_and_report)
    main()
