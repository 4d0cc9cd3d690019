"""Typed configs for ``python -m experiments.run``: schemas, range rules, the experiment registry.

The YAML files in ``configs/`` hold every default; the dataclasses here say what each
key must be. ``configs/config.yaml`` lists :class:`Config` (stored as ``schema/config``)
first in its defaults list, and each ``configs/experiment/NAME.yaml`` lists the schema
of its ``experiment`` section, so hydra checks types, enums and unknown keys while it
composes (the structured-config-schema pattern of hydra's docs)::

    # configs/experiment/carmen.yaml
    # @package _global_
    defaults:
      - /schema/experiment/carmen@experiment
    experiment:
      name: carmen
      odometry_dropout: 0.0

Schema fields are ``MISSING`` (``???``): the value comes from the YAML, and a key the
YAML leaves out is reported as required by :func:`check_config`. Range rules sit on the
fields (:func:`~experiments.rules.rule`), cross-field rules in a ``validate(cfg, path)``
static method of the dataclass (:mod:`experiments.rules`); :func:`check_config` runs
both once, after composition. Every failure is a :class:`ConfigError` of one line,
e.g. ``experiment.num_seeds must be >= 1, got 0``;
:func:`config_error_message` gives hydra's and OmegaConf's own type errors that form.

An experiment registers its runner and schema with :func:`register_experiment`.
Experiments without a schema yet keep an open (untyped) ``experiment`` section, and
their extra top-level keys are accepted, until they register one.
"""

import dataclasses
import os
import re
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

from hydra.core.config_store import ConfigStore
from omegaconf import MISSING, DictConfig, ListConfig, OmegaConf
from omegaconf.errors import (
    ConfigAttributeError,
    ConfigKeyError,
    MissingMandatoryValue,
    OmegaConfBaseException,
    ValidationError,
)

from experiments.rules import (  # noqa: F401  (the schemas' building blocks, used from here)
    ConfigError,
    Rule,
    config_errors,
    key_path,
    require,
    require_at_most,
    rule,
)

CONFIG_DIR = os.path.join(os.path.dirname(os.path.dirname(os.path.abspath(__file__))), "configs")


# ------------------------------------------------------------------ the shared schema


@dataclass
class MissingOdometryConfig:
    """A random walk of ``walk_std`` (m, m, rad) per step where a log has no odometry."""

    enabled: bool = MISSING
    walk_std: list[float] = MISSING  # checked by MissingOdometryMotionModel.create
    constant_velocity: bool = MISSING


@dataclass
class FilterConfig:
    resampler: str = MISSING  # a name jaxloc.filters.particle_filter knows
    ess_threshold: float = rule(gt=0, le=1)
    init_std: list[float] = rule(ge=0, length=3)


@dataclass
class RecoveryConfig:
    """Augmented MCL (:class:`jaxloc.filters.AugmentedMCL` checks the values)."""

    enabled: bool = MISSING
    alpha_slow: float = MISSING
    alpha_fast: float = MISSING
    max_injection: float = MISSING


@dataclass
class KLDConfig:
    """KLD sampling (:class:`jaxloc.filters.KLDSampling` checks the values)."""

    enabled: bool = MISSING
    epsilon: float = MISSING
    delta: float = MISSING
    bin_size: list[float] = MISSING
    min_particles: int = MISSING


@dataclass
class ExperimentConfig:
    """Base of every experiment section: ``name`` picks the registered runner."""

    name: str = MISSING


@dataclass
class Config:
    """The top level of ``configs/config.yaml``, shared by every experiment.

    ``motion`` and ``sensor`` are ``_target_`` nodes: hydra instantiates them and the
    models' ``create()`` checks their parameters. ``experiment`` is typed by the
    experiment's own schema (a subclass of :class:`ExperimentConfig`).
    """

    seed: int = MISSING
    num_particles: int = rule(ge=1)
    max_beams: int = rule(ge=1)
    dataset: str = MISSING
    data_root: str | None = MISSING
    progress: bool = MISSING
    chunk_size: int = rule(ge=1)
    snapshot_every: int = rule(ge=0)
    motion: dict[str, Any] = MISSING
    missing_odometry: MissingOdometryConfig = MISSING
    sensor: dict[str, Any] = MISSING
    filter: FilterConfig = MISSING
    recovery: RecoveryConfig = MISSING
    kld: KLDConfig = MISSING
    experiment: Any = MISSING


# ------------------------------------------------------------------ registry


@dataclass(frozen=True)
class Experiment:
    """A registered experiment: its runner ``(cfg, out) -> metrics dict`` and schemas."""

    name: str
    runner: Callable
    schema: type | None = None
    root: type | None = None


EXPERIMENTS: dict[str, Experiment] = {}


def _open(schema: type) -> DictConfig:
    # Top-level keys of experiments without a root schema stay accepted (their types
    # unchecked); check_config rejects unknown keys once an experiment is typed.
    node = OmegaConf.structured(schema)
    OmegaConf.set_struct(node, False)
    return node


def register_experiment(
    name: str, schema: type | None, runner: Callable, root: type | None = None
) -> Experiment:
    """Register ``runner`` as ``experiment=name`` with the schema of its section.

    Args:
        name: the experiment's name (``configs/experiment/NAME.yaml``, ``experiment.name``).
        schema: a dataclass subclassing :class:`ExperimentConfig`, stored in hydra's
            ConfigStore as ``schema/experiment/NAME``; the YAML lists it in its
            defaults as ``/schema/experiment/NAME@experiment``. ``None``: the section
            stays an open mapping (not typed yet).
        runner: ``runner(cfg, out) -> dict`` of metrics (``out``: :class:`Outputs`).
        root: for an experiment with top-level keys of its own (e.g. ``runs``), a
            subclass of :class:`Config` declaring them (and ``experiment: schema``),
            stored as ``schema/root/NAME`` and listed as ``/schema/root/NAME@_here_``.

    Registering the same runner again without schemas keeps the typed entry.

    Raises:
        ValueError: ``name`` is registered already by another runner.
    """
    known = EXPERIMENTS.get(name)
    if known is not None and (known.runner.__module__, known.runner.__qualname__) != (
        runner.__module__,
        runner.__qualname__,
    ):
        raise ValueError(f"experiment {name!r} is registered already ({known.runner.__module__})")
    if known is not None and schema is None and root is None:
        return known  # the same runner again, without schemas: keep the typed entry
    store = ConfigStore.instance()
    if schema is not None:
        store.store(group="schema/experiment", name=name, node=schema)
    if root is not None:
        store.store(group="schema/root", name=name, node=root)
    EXPERIMENTS[name] = Experiment(name=name, runner=runner, schema=schema, root=root)
    return EXPERIMENTS[name]


ConfigStore.instance().store(group="schema", name="config", node=_open(Config), package="_global_")


# ------------------------------------------------------------------ checking


def check_node(node: DictConfig, path: str = "") -> None:
    """Range rules and ``validate`` hooks of a typed node and of the typed nodes below it
    (``path``: the node's key in messages; open mappings are skipped).

    Raises:
        ConfigError: the first rule that fails, as one line.
    """
    schema = OmegaConf.get_type(node)
    if not dataclasses.is_dataclass(schema):
        return  # an open mapping (a _target_ node, an untyped section)
    for spec in dataclasses.fields(schema):
        key = key_path(path, spec.name)
        value = node[spec.name]
        if "rule" in spec.metadata:
            spec.metadata["rule"].check(value, key)
        if isinstance(value, DictConfig):
            check_node(value, key)
        elif isinstance(value, ListConfig):
            for index, item in enumerate(value):
                if isinstance(item, DictConfig):
                    check_node(item, f"{key}[{index}]")
    validate = getattr(schema, "validate", None)
    if validate is not None:
        validate(node, path)


def check_config(cfg: DictConfig) -> None:
    """Check a composed config once: required keys, the experiment's name and schema,
    unknown top-level keys of a typed experiment, range rules and ``validate`` hooks.

    Raises:
        ConfigError: one line naming the key, the value and what is allowed.
    """
    missing = sorted(OmegaConf.missing_keys(cfg))
    if missing:
        raise ConfigError(f"{missing[0]} is required: set it in the YAML or as {missing[0]}=...")
    name = cfg.experiment.name
    if name not in EXPERIMENTS:
        raise ConfigError(f"unknown experiment {name!r}; known: {', '.join(sorted(EXPERIMENTS))}")
    experiment = EXPERIMENTS[name]
    if experiment.schema is not None and not issubclass(
        OmegaConf.get_type(cfg.experiment) or dict, experiment.schema
    ):
        raise ConfigError(
            f"experiment {name!r}: its section is not typed by {experiment.schema.__name__} "
            f"(choose it with experiment={name}; configs/experiment/{name}.yaml lists "
            f"/schema/experiment/{name}@experiment in its defaults)"
        )
    if experiment.schema is not None:
        declared = {spec.name for spec in dataclasses.fields(OmegaConf.get_type(cfg))}
        unknown = sorted(set(cfg) - declared)
        if unknown:
            raise ConfigError(
                f"unknown top-level key {unknown[0]!r} for experiment {name!r} "
                f"(declare it in a root schema: register_experiment(..., root=...))"
            )
    check_node(cfg)


def compose_config(overrides: Sequence[str] = (), config_dir: str = CONFIG_DIR) -> DictConfig:
    """The checked config of ``python -m experiments.run OVERRIDES`` (hydra's compose API,
    without the run folder), for tests and notebooks.

    Example::

        cfg = compose_config(["experiment=carmen", "dataset=aces"])

    Raises:
        ConfigError: a composition error (a wrong type, an unknown key) or a rule of
            :func:`check_config`, as one line.
    """
    from hydra import compose, initialize_config_dir

    try:
        with initialize_config_dir(config_dir=os.path.abspath(config_dir), version_base=None):
            cfg = compose(config_name="config", overrides=list(overrides))
    except Exception as error:
        message = config_error_message(error)
        if message is None:
            raise
        raise ConfigError(message) from None
    check_config(cfg)
    return cfg


# ------------------------------------------------------------------ hydra's errors, one line

_CONVERSION = re.compile(r"could not be converted to (\w+)")
_TYPES = {
    "Integer": "an integer",
    "Float": "a number",
    "Boolean": "true or false",
    "String": "a string",
}


def config_error_message(error: BaseException) -> str | None:
    """One line for an OmegaConf error raised while composing or reading a config (or
    hydra's exception wrapping one), naming the key; ``None`` for any other error.

    Example: ``num_particles=abc`` gives ``num_particles must be an integer, got 'abc'``.
    """
    cause = error
    while cause is not None and not isinstance(cause, OmegaConfBaseException):
        cause = cause.__cause__ or cause.__context__
    if cause is None:
        return None
    key = cause.full_key or str(cause.key or "")
    text = (cause.msg or str(cause)).splitlines()[0]
    if isinstance(cause, ValidationError):
        converted = _CONVERSION.search(text)
        if converted and converted.group(1) in _TYPES:
            return f"{key} must be {_TYPES[converted.group(1)]}, got {cause.value!r}"
        choices = re.search(r"expected one of \[(.*)\]", text)
        if choices:
            return f"{key} must be one of {choices.group(1)}, got {cause.value!r}"
        if "is not a valid bool" in text:
            return f"{key} must be true or false, got {cause.value!r}"
        if "is not Optional" in text or "Incompatible value 'None'" in text:
            return f"{key} must not be null"
        if "Cannot assign" in text:
            return f"{key} has the wrong type: {text}"
    if isinstance(cause, MissingMandatoryValue):
        return f"{key} is required: set it in the YAML or as {key}=..."
    if isinstance(cause, ConfigKeyError | ConfigAttributeError):
        parent = cause.parent_node
        known = f"; known: {', '.join(map(str, parent))}" if isinstance(parent, DictConfig) else ""
        return f"unknown config key {key!r}{known}"
    return f"{key}: {text}" if key else text
