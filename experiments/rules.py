"""Range and cross-field rules of the experiment config schemas, and their one-line error.

:func:`rule` puts a range rule on a schema field (checked by
:func:`experiments.config.check_config` after hydra composes the config);
:func:`require` and :func:`require_at_most` state the cross-field rules of a schema's
``validate(cfg, path)`` hook. Every failure is a :class:`ConfigError` of one line:
``experiment.num_seeds must be >= 1, got 0``.
"""

import contextlib
import math
from dataclasses import dataclass, field
from typing import Any

from omegaconf import MISSING, ListConfig, OmegaConf


class ConfigError(ValueError):
    """A bad configuration value or input file, reported as one line."""


@contextlib.contextmanager
def config_errors(where: str, kinds: tuple[type[Exception], ...] = (ValueError,)):
    """Report a model's or builder's own check, raised inside the block, as the config
    error of ``where``: ``with config_errors("experiment.sensor"): Model.create(...)``
    turns ``ValueError: k must be >= 1, got 0`` into ``experiment.sensor: k must be
    >= 1, got 0``. A :class:`ConfigError` passes through unchanged."""
    try:
        yield
    except ConfigError:
        raise
    except kinds as error:
        raise ConfigError(f"{where}: {error}") from None


# ------------------------------------------------------------------ range rules


@dataclass(frozen=True)
class Rule:
    """Bounds on a number, or on every number of a (nested) list, and the list's length."""

    ge: float | None = None
    gt: float | None = None
    le: float | None = None
    lt: float | None = None
    length: int | None = None
    min_length: int | None = None
    max_length: int | None = None

    def allowed(self) -> str:
        """What the rule allows, as an error message says it (``>= 1``, ``in (0, 1]``)."""
        low = (self.ge, "[", ">=") if self.ge is not None else (self.gt, "(", ">")
        high = (self.le, "]", "<=") if self.le is not None else (self.lt, ")", "<")
        if low[0] is not None and high[0] is not None:
            return f"in {low[1]}{low[0]:g}, {high[0]:g}{high[1]}"
        if low[0] is not None:
            return f"{low[2]} {low[0]:g}"
        if high[0] is not None:
            return f"{high[2]} {high[0]:g}"
        return "a finite number"

    def _check_length(self, value, key: str) -> None:
        count, shown = (
            len(value),
            OmegaConf.to_container(value) if isinstance(value, ListConfig) else list(value),
        )
        if self.length is not None and count != self.length:
            raise ConfigError(f"{key} must have {self.length} entries, got {shown}")
        if self.min_length is not None and count < self.min_length:
            raise ConfigError(f"{key} must have at least {self.min_length} entries, got {shown}")
        if self.max_length is not None and count > self.max_length:
            raise ConfigError(f"{key} must have at most {self.max_length} entries, got {shown}")

    def holds(self, value: float) -> bool:
        return (
            math.isfinite(value)
            and (self.ge is None or value >= self.ge)
            and (self.gt is None or value > self.gt)
            and (self.le is None or value <= self.le)
            and (self.lt is None or value < self.lt)
        )

    def check(self, value: Any, key: str, outer: bool = True) -> None:
        """Raise a one-line :class:`ConfigError` naming ``key`` if ``value`` breaks the rule
        (the lengths apply to the outer list, the bounds to every number in it)."""
        if isinstance(value, ListConfig | list | tuple):
            if outer:
                self._check_length(value, key)
            for index, item in enumerate(value):
                self.check(item, f"{key}[{index}]", outer=False)
            return
        if value is None or isinstance(value, str | bool):
            return  # an Optional field at null, or a list of names / flags: nothing to bound
        if not self.holds(float(value)):
            raise ConfigError(f"{key} must be {self.allowed()}, got {value}")


def rule(
    *,
    ge: float | None = None,
    gt: float | None = None,
    le: float | None = None,
    lt: float | None = None,
    length: int | None = None,
    min_length: int | None = None,
    max_length: int | None = None,
    default: Any = MISSING,
) -> Any:
    """A schema field with a range rule, checked by :func:`check_config`.

    The bounds apply to the value, or to every number of a (nested) list field;
    ``length``, ``min_length`` and ``max_length`` bound the list's length. A ``None``
    (an Optional field at null) passes. The default stays ``MISSING``: the YAML gives
    the value.

    Example::

        @dataclass
        class FilterConfig:
            ess_threshold: float = rule(gt=0, le=1)       # "... must be in (0, 1]"
            init_std: list[float] = rule(ge=0, length=3)  # 3 entries, each >= 0
    """
    bounds = Rule(ge, gt, le, lt, length, min_length, max_length)
    metadata = {"rule": bounds}
    if isinstance(default, list | dict):
        return field(default_factory=lambda: type(default)(default), metadata=metadata)
    return field(default=default, metadata=metadata)


def key_path(path: str, name: str) -> str:
    """``path.name``, or ``name`` at the top level (for messages of ``validate`` hooks)."""
    return f"{path}.{name}" if path else name


def require(holds: bool, path: str, name: str, allowed: str, value: Any) -> None:
    """A cross-field rule of a ``validate`` hook: unless ``holds``, raise
    ``ConfigError("PATH.NAME must be ALLOWED, got VALUE")``.

    Example::

        require(cfg.body_radius < cfg.outer_radius, path, "body_radius",
                f"< outer_radius = {cfg.outer_radius:g}", cfg.body_radius)
    """
    if not holds:
        shown = OmegaConf.to_container(value) if isinstance(value, ListConfig) else value
        raise ConfigError(f"{key_path(path, name)} must be {allowed}, got {shown}")


def require_at_most(value: Any, high: float, path: str, name: str, bound: str) -> None:
    """``value`` (a number, or each number of a list) ``<= high``; the message names
    ``bound``, the expression ``high`` comes from: ``... must be <= BOUND = HIGH``."""
    items = enumerate(value) if isinstance(value, ListConfig | list) else [(None, value)]
    for index, item in items:
        where = name if index is None else f"{name}[{index}]"
        require(item <= high, path, where, f"<= {bound} = {high:g}", item)
