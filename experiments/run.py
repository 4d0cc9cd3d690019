"""jaxloc experiments (hydra): ``python -m experiments.run [experiment=NAME] [key=value ...]``.

``experiment=NAME`` picks one of the registered experiments (``default``: a simulated
world; ``carmen``, ``carmen_global``, ``wean``: recorded logs; the paper experiments).
The config is composed from ``configs/`` and checked against the experiments' schemas
(:mod:`experiments.config`); a bad value stops the run with one line such as
``jaxloc: error: num_particles must be >= 1, got 0``. Each run writes ``config.yaml``,
``metrics.json``, TUM trajectories and PNG plots into hydra's run folder, all or
nothing: files are staged and moved into place at the end, ``metrics.json`` last.
A run that fails leaves no folder behind: hydra's own files (``.hydra/`` and the
``*.log`` of its logging) are removed with the run folder when nothing else is in it.
The warnings a run raises (e.g. a TUM file written with index timestamps) are listed
under ``warnings`` in ``metrics.json``; the key is absent when there were none. The
printed summary (:func:`summary_lines`) fits one screen.
"""

from __future__ import annotations

import logging
import math
import os
import shutil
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
    carmen,
    gradient_bias,
    kumar2014,
    mcl,
    montecarlo,
    moore2004,
    olszewski,
    scan_matching,
    schenderlein2007,
    uwb,
)
from experiments.common import Outputs
from experiments.config import EXPERIMENTS, ConfigError, check_config, config_error_message

# jax reports at INFO that it found no TPU (or GPU) before it falls back to the CPU, and
# hydra's logging (root level INFO) would print that line on every run; its warnings show.
logging.getLogger("jax._src.xla_bridge").setLevel(logging.WARNING)

RUNNERS = {name: experiment.runner for name, experiment in EXPERIMENTS.items()}


SUMMARY_WIDTH = 88
"""Width at which the printed summary wraps its lists."""
SUMMARY_VALUES = 18
"""Most values the printed summary shows, besides its header, times, warnings and the
pointer to ``metrics.json`` (at most two lines)."""


def _shown(value) -> str:
    """A value as the summary prints it: floats to 4 significant digits, JSON words,
    strings cut at 40 characters."""
    if value is None or isinstance(value, bool):
        return {None: "null", True: "true", False: "false"}[value]
    if isinstance(value, float):
        return f"{value:.4g}"
    text = str(value)
    return text if len(text) <= 40 else text[:37] + "..."


def _wrapped(words: list[str], lead: str, indent: str) -> list[str]:
    """``words`` (each kept whole) joined by spaces after ``lead``, wrapped at
    :data:`SUMMARY_WIDTH`; continuation lines start with ``indent``."""
    lines, line = [], lead + words[0]
    for word in words[1:]:
        if len(line) + 1 + len(word) > SUMMARY_WIDTH:
            lines.append(line)
            line = indent + word
        else:
            line += " " + word
    return lines + [line]


def _listed(items: list[str]) -> list[str]:
    """``items`` with a comma after all but the last (words for :func:`_wrapped`)."""
    return [item + "," for item in items[:-1]] + items[-1:]


def summary_lines(name: str, result: dict, run_dir: str) -> list[str]:
    """The run's summary for the terminal, one screen at most (about 25 lines).

    A header with the experiment, its seed and the run folder; then, in key order and
    at most :data:`SUMMARY_VALUES` of them, the top-level values and the entries of
    each small section (at most 4 plain values, e.g. ``corridor_rmse_m``) as
    ``section.key``, keys aligned, floats to 4 significant digits; the ``*_time_s``
    values on one line, ``time_s``; the number of ``warnings``; and a last line that
    points to ``metrics.json`` and names what else it holds (larger sections, or their
    number when they do not fit in two lines; lists; values left out).

    Example:
        >>> result = {"seed": 0, "rmse_m": 0.123456, "total_time_s": 12.5,
        ...           "detail": {"a": 1, "b": [1, 2]}, "per_seed": [1.0, 2.0]}
        >>> print("\\n".join(summary_lines("demo", result, "out")))
        jaxloc experiment 'demo', seed 0 -> out
          rmse_m  0.1235
          time_s  total 12.5
          full results: out/metrics.json (also: detail, 1 list)
    """
    values, times, sections, lists = [], {}, [], 0
    for key in sorted(result):
        value = result[key]
        if key in ("experiment", "seed", "warnings"):
            continue
        if isinstance(value, dict):
            if len(value) <= 4 and not any(isinstance(v, dict | list) for v in value.values()):
                values += [(f"{key}.{sub}", _shown(value[sub])) for sub in sorted(value)]
            else:
                sections.append(key)
        elif isinstance(value, list):
            lists += 1
        elif key.endswith("time_s") and type(value) in (float, int):
            times[key.removesuffix("time_s").rstrip("_") or "time"] = float(value)
        else:
            values.append((key, _shown(value)))
    rows = [(key, [text]) for key, text in values[:SUMMARY_VALUES]]
    if times:
        order = sorted(times, key=lambda k: (k != "total", k))
        rows.append(("time_s", [f"{k} {_shown(times[k])}" for k in order]))
    if result.get("warnings"):
        rows.append(("warnings", [f"{len(result['warnings'])} (listed in metrics.json)"]))
    width = max((len(key) for key, _ in rows), default=0)
    seed = f", seed {result['seed']}" if "seed" in result else ""
    lines = [f"jaxloc experiment {name!r}{seed} -> {run_dir}"]
    for key, items in rows:
        lines += _wrapped(_listed(items), f"  {key:<{width}}  ", " " * (width + 4))
    counted = []
    if lists:
        counted.append(f"{lists} list" + "s" * (lists > 1))
    left_out = len(values) - SUMMARY_VALUES
    if left_out > 0:
        counted.append(f"{left_out} more value" + "s" * (left_out > 1))
    pointer = _pointer(os.path.join(run_dir, "metrics.json"), sections + counted)
    if len(pointer) > 2:  # too many sections to name: count them
        pointer = _pointer(
            os.path.join(run_dir, "metrics.json"), [f"{len(sections)} sections"] + counted
        )
    return lines + pointer


def _pointer(path: str, also: list[str]) -> list[str]:
    """The summary's last line(s): where the full results are and what else they hold."""
    words = ["full results:", path]
    if also:
        words += ["(also:", *_listed(also)]
        words[-1] += ")"
    return _wrapped(words, "  ", "    ")


def print_summary(name: str, result: dict, run_dir: str) -> None:
    """Print :func:`summary_lines` after a blank line."""
    print("\n" + "\n".join(summary_lines(name, result, run_dir)))


def _hydra_leftovers_only(run_dir: str) -> bool:
    """Whether ``run_dir`` holds nothing but what hydra writes before a job runs: its
    ``.hydra/`` folder (``hydra.output_subdir``) and the ``*.log`` of its logging."""
    if not os.path.isdir(run_dir):
        return False
    subdir = HydraConfig.get().output_subdir if HydraConfig.initialized() else ".hydra"
    for entry in os.listdir(run_dir):
        path = os.path.join(run_dir, entry)
        if entry == subdir and os.path.isdir(path):
            continue
        if entry.endswith(".log") and os.path.isfile(path):
            continue
        return False
    return True


def remove_failed_run_dir(run_dir: str) -> bool:
    """Remove the folder of a run that failed if it holds only hydra's own files
    (:func:`_hydra_leftovers_only`); returns whether it was removed."""
    if not _hydra_leftovers_only(run_dir):
        return False
    shutil.rmtree(run_dir, ignore_errors=True)
    return not os.path.exists(run_dir)


def run_experiment(cfg: DictConfig, run_dir: str) -> dict:
    """Check ``cfg``, run its experiment and write its outputs into ``run_dir``.

    Returns the metrics written to ``run_dir/metrics.json``: the runner's, with
    ``total_time_s``, ``experiment``, ``seed`` and, when the run raised user warnings,
    ``warnings`` (their messages). Non-finite top-level floats are written as ``null``.
    On any error nothing is written, the run folder is removed if only hydra's files
    are in it (:func:`remove_failed_run_dir`), and the error propagates.
    """
    out = None
    try:
        check_config(cfg)
        out = Outputs(run_dir)
        start = time.perf_counter()
        with out.recording_warnings():
            result = EXPERIMENTS[cfg.experiment.name].runner(cfg, out)
        result["total_time_s"] = time.perf_counter() - start
        result["experiment"] = cfg.experiment.name
        result["seed"] = int(cfg.seed)
        if out.warnings:
            result["warnings"] = list(out.warnings)
        for key, value in list(result.items()):
            if isinstance(value, float) and not math.isfinite(value):
                result[key] = None
        with open(out.path("config.yaml"), "w") as handle:
            handle.write(OmegaConf.to_yaml(cfg, resolve=True))
        out.write_json("metrics.json", result)
        out.commit()
    except BaseException:
        if out is not None:
            out.discard()
        remove_failed_run_dir(run_dir)
        raise
    return result


@hydra.main(version_base=None, config_path="../configs", config_name="config")
def main(cfg: DictConfig) -> None:
    run_dir = HydraConfig.get().runtime.output_dir
    try:
        result = run_experiment(cfg, run_dir)
    except ConfigError as error:
        sys.exit(f"jaxloc: error: {error}")
    except Exception as error:
        message = config_error_message(error)  # e.g. reading a key the config lacks
        if message is not None:
            sys.exit(f"jaxloc: error: {message}")
        raise
    print_summary(cfg.experiment.name, result, run_dir)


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
