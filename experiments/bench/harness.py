"""The benchmark harness: timing, machine information, JSON and markdown output, and the
registry of benchmark areas.

Timing. Every time is a wall time from ``time.perf_counter`` around a call whose result
is passed to ``jax.block_until_ready`` (:func:`block`), so asynchronous dispatch is not
mistaken for speed. :func:`median_time` runs a function ``warmup`` times, then reports
the median of ``repetitions`` runs; :func:`paired_times` does the same for a JAX function
and its baseline *alternately* (JAX, baseline, JAX, baseline, ...), so that both see the
same background load on a shared machine and their ratio is fair. :func:`compile_jit`
measures compilation apart: ``jax.jit(f).lower(*args).compile()``.

Areas. A benchmark area (``experiments/bench/mcl.py``, ``dpf.py``, ...) calls
:func:`register` once, at import, with its name, a ``run(quick, options, say)`` function
that returns its entries of the JSON report, a ``tables(entries)`` function that returns
its markdown tables, and optionally its own command-line options.
``python -m experiments.bench`` imports the areas and runs them in registration order.

Example::

    from experiments.bench import harness

    def run(quick, options, say):
        seconds, _ = harness.median_time(lambda: sum(range(1000)), 5, 1)
        return {"toy": {"median_s": seconds}}

    def tables(entries):
        return harness.markdown_table(
            ["benchmark", "time"], [["toy", harness.format_seconds(entries["toy"]["median_s"])]],
            "lr",
        )

    harness.register("toy", "A toy benchmark", run, tables)
"""

from __future__ import annotations

import argparse
import dataclasses
import datetime
import json
import os
import platform
import sys
import tempfile
import time
from collections.abc import Callable, Sequence
from typing import Any

import jax
import numpy as np

__all__ = [
    "Area",
    "block",
    "compile_jit",
    "format_seconds",
    "machine_info",
    "markdown_document",
    "markdown_table",
    "median_time",
    "paired_times",
    "register",
    "registered",
    "say",
    "write_json",
    "write_text",
]

Say = Callable[[str], None]


def say(text: str) -> None:
    """Progress output: one line to stderr, flushed (stdout carries the tables)."""
    print(text, file=sys.stderr, flush=True)


# ============================================================================ timing


def block(value):
    """``jax.block_until_ready(value)``: wait for every array in ``value``."""
    return jax.block_until_ready(value)


def median_time(fn: Callable[[], Any], repetitions: int, warmup: int) -> tuple[float, list[float]]:
    """Median wall time of ``fn()`` (blocked until ready) over ``repetitions`` runs, after
    ``warmup`` untimed runs; returns ``(median_s, times_s)``."""
    for _ in range(warmup):
        block(fn())
    times = []
    for _ in range(repetitions):
        start = time.perf_counter()
        block(fn())
        times.append(time.perf_counter() - start)
    return float(np.median(times)), times


def paired_times(
    jax_fn: Callable[[], Any], numpy_fn: Callable[[], Any], repetitions: int, warmup: int
) -> tuple[float, list[float], float, list[float]]:
    """Medians of ``jax_fn`` and ``numpy_fn``, timed alternately (so that both sides
    see the same background load on a shared machine).

    Returns ``(jax_median_s, jax_times_s, numpy_median_s, numpy_times_s)``."""
    for _ in range(warmup):
        block(jax_fn())
        block(numpy_fn())
    jax_times, numpy_times = [], []
    for _ in range(repetitions):
        for fn, times in ((jax_fn, jax_times), (numpy_fn, numpy_times)):
            start = time.perf_counter()
            block(fn())
            times.append(time.perf_counter() - start)
    return float(np.median(jax_times)), jax_times, float(np.median(numpy_times)), numpy_times


def compile_jit(fn: Callable, *args, static_argnums=()):
    """``(compiled, seconds)`` of ``jax.jit(fn).lower(*args).compile()``."""
    start = time.perf_counter()
    compiled = jax.jit(fn, static_argnums=static_argnums).lower(*args).compile()
    return compiled, time.perf_counter() - start


# ============================================================================ machine


def cpu_model() -> str:
    """The CPU's model name (``/proc/cpuinfo`` on Linux, else ``platform.processor()``)."""
    try:
        with open("/proc/cpuinfo") as stream:
            for line in stream:
                if line.lower().startswith("model name"):
                    return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or platform.machine()


def machine_info() -> dict:
    """What a timing depends on: CPU model and count, load average, devices, versions and
    the date (local time, ISO 8601)."""
    return {
        "cpu_model": cpu_model(),
        "cpu_count": os.cpu_count(),
        "jax_version": jax.__version__,
        "numpy_version": np.__version__,
        "devices": [str(d) for d in jax.devices()],
        "platform": platform.platform(),
        "processor": platform.processor(),
        "python": sys.version.split()[0],
        "load_average_1_5_15min": list(os.getloadavg()),
        "date": datetime.datetime.now().astimezone().isoformat(timespec="seconds"),
    }


# ============================================================================ output


def _atomic_write(path: str, text: str, suffix: str) -> None:
    folder = os.path.dirname(os.path.abspath(path))
    os.makedirs(folder, exist_ok=True)
    descriptor, temporary = tempfile.mkstemp(dir=folder, prefix=".bench-", suffix=suffix)
    try:
        with os.fdopen(descriptor, "w") as stream:
            stream.write(text)
        os.replace(temporary, path)
    except BaseException:
        if os.path.exists(temporary):
            os.remove(temporary)
        raise


def write_json(path: str, payload: dict) -> None:
    """Atomic write: a temporary file in the same folder, then ``os.replace``."""
    _atomic_write(path, json.dumps(payload, indent=2) + "\n", ".json.part")


def write_text(path: str, text: str) -> None:
    """Atomic write of a text file (the markdown report), creating its folder."""
    _atomic_write(path, text if text.endswith("\n") else text + "\n", ".md.part")


def format_seconds(seconds: float) -> str:
    """``"12.3 us"``, ``"4.567 ms"`` or ``"1.234 s"``."""
    if seconds < 1e-3:
        return f"{seconds * 1e6:.1f} us"
    if seconds < 1.0:
        return f"{seconds * 1e3:.3f} ms"
    return f"{seconds:.3f} s"


def markdown_table(header: Sequence[str], rows: Sequence[Sequence[str]], align: str) -> str:
    """A markdown table: ``align`` has one letter per column, ``l`` (left) or ``r`` (right).

    >>> print(markdown_table(["name", "value"], [["a", "1"]], "lr"))
    | name | value |
    |---|---:|
    | a | 1 |
    """
    if len(align) != len(header) or set(align) - {"l", "r"}:
        raise ValueError(f"align must be one of l, r per column ({len(header)}), got {align!r}")
    rules = {"l": "---", "r": "---:"}
    lines = ["| " + " | ".join(header) + " |", "|" + "|".join(rules[a] for a in align) + "|"]
    for row in rows:
        if len(row) != len(header):
            raise ValueError(f"row must have {len(header)} cells, got {len(row)}: {row!r}")
        lines.append("| " + " | ".join(row) + " |")
    return "\n".join(lines)


def markdown_document(payload: dict, sections: Sequence[tuple[str, str]]) -> str:
    """The markdown report of one run: date, machine and load at the top, then one
    section ``(title, tables)`` per area."""
    machine = payload["machine"]
    start, end = machine["load_average_at_start"], machine["load_average_1_5_15min"]
    lines = [
        "# Benchmarks",
        "",
        f"Written by `python -m experiments.bench` ({payload['mode']} sizes) on "
        f"{machine['date']}, in {payload['wall_time_s']:.0f} s.",
        "",
        f"Machine: {machine['cpu_model']}, {machine['cpu_count']} CPUs "
        f"({', '.join(machine['devices'])}); {machine['platform']}; Python "
        f"{machine['python']}, jax {machine['jax_version']}, numpy {machine['numpy_version']}.",
        f"Load average (1, 5, 15 min): {', '.join(f'{x:.2f}' for x in start)} at the start, "
        f"{', '.join(f'{x:.2f}' for x in end)} at the end (a load above the CPU count means "
        "other processes shared the CPUs).",
        "",
        "Times are medians over repetitions after compilation and warm-up; each JAX function "
        "and its baseline are timed alternately in the same run. Ratios are baseline time / "
        "JAX time, so > 1 means JAX is faster.",
    ]
    for title, tables in sections:
        lines += ["", f"## {title}", "", tables.rstrip("\n")]
    return "\n".join(lines) + "\n"


# ============================================================================ registry


@dataclasses.dataclass(frozen=True)
class Area:
    """One benchmark area.

    ``run(quick, options, say)`` runs it (``quick``: small sizes; ``options``: the parsed
    command line; ``say``: progress lines) and returns its entries of the JSON report;
    ``tables(entries)`` returns its markdown tables; ``add_options(group)`` adds its
    command-line options to an ``argparse`` argument group."""

    name: str
    title: str
    run: Callable[[bool, argparse.Namespace, Say], dict[str, Any]]
    tables: Callable[[dict[str, Any]], str]
    add_options: Callable[[Any], None] | None = None


_AREAS: dict[str, Area] = {}


def register(
    name: str,
    title: str,
    run: Callable[[bool, argparse.Namespace, Say], dict[str, Any]],
    tables: Callable[[dict[str, Any]], str],
    add_options: Callable[[Any], None] | None = None,
) -> Area:
    """Register a benchmark area under ``name`` (the ``--only`` name); returns it."""
    if name in _AREAS:
        raise ValueError(f"benchmark area {name!r} is registered already")
    area = Area(name, title, run, tables, add_options)
    _AREAS[name] = area
    return area


def registered() -> dict[str, Area]:
    """The registered areas, by name, in registration order."""
    return dict(_AREAS)
