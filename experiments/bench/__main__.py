"""Run the speed benchmarks: ``python -m experiments.bench [--quick] [--only AREA ...]
[--output PATH] [--markdown PATH]`` (see :mod:`experiments.bench`)."""

from __future__ import annotations

import argparse
import os
import sys
import time

import jax

# Each area module registers itself with the harness when imported.
from experiments.bench import (  # noqa: F401
    aoa,
    calibration,
    dpf,
    harness,
    histograms,
    mcl,
    ranges,
    scan_matching,
    texture,
)

# The order the areas run in; an area registered but not listed runs after these.
RUN_ORDER = (
    "mcl",
    "calibration",
    "scan_matching",
    "ranges",
    "dpf",
    "histograms",
    "texture",
    "aoa",
)
DEFAULT_MARKDOWN = os.path.join("docs", "benchmarks.md")


def areas() -> dict[str, harness.Area]:
    """The registered areas, by name, in :data:`RUN_ORDER`."""
    rank = {name: index for index, name in enumerate(RUN_ORDER)}
    ordered = sorted(harness.registered().values(), key=lambda a: rank.get(a.name, len(rank)))
    return {area.name: area for area in ordered}


def parser() -> argparse.ArgumentParser:
    """The command line: the harness options and each area's own."""
    known = areas()
    result = argparse.ArgumentParser(
        prog="python -m experiments.bench",
        description="jaxloc speed benchmarks: JAX against NumPy / OpenCV / SciPy baselines.",
    )
    result.add_argument("--quick", action="store_true", help="small sizes (smoke run)")
    result.add_argument("--output", default="bench.json", help="JSON report path")
    result.add_argument(
        "--markdown",
        default=None,
        metavar="PATH",
        help=f"markdown tables path (default: {DEFAULT_MARKDOWN} for a full run of every "
        "area; otherwise written only when given)",
    )
    result.add_argument(
        "--only",
        nargs="+",
        choices=list(known),
        metavar="AREA",
        help=f"run only these areas (of: {', '.join(known)})",
    )
    for area in known.values():
        if area.add_options is not None:
            area.add_options(result.add_argument_group(f"{area.name} options"))
    return result


def main(argv=None) -> dict:
    """Run the selected areas; write the JSON report (and the markdown tables); return
    the report."""
    args = parser().parse_args(argv)
    jax.config.update("jax_numpy_rank_promotion", "raise")
    selected = [area for name, area in areas().items() if not args.only or name in args.only]
    start = time.perf_counter()
    load_before = list(os.getloadavg())
    payload: dict = {"mode": "quick" if args.quick else "full"}
    sections = []
    for area in selected:
        harness.say(f"{area.name}:")
        entries = area.run(args.quick, args, harness.say)
        clash = sorted(set(entries) & set(payload))
        if clash:
            raise RuntimeError(f"benchmark area {area.name!r} reports keys already set: {clash}")
        payload.update(entries)
        tables = area.tables(entries)
        print(tables + "\n", flush=True)
        sections.append((area.title, tables))
    elapsed = time.perf_counter() - start
    payload["machine"] = {**harness.machine_info(), "load_average_at_start": load_before}
    payload["dtype"] = "float32"
    payload["wall_time_s"] = elapsed
    harness.write_json(args.output, payload)
    markdown = args.markdown
    if markdown is None and not args.quick and not args.only:
        markdown = DEFAULT_MARKDOWN
    if markdown:
        harness.write_text(markdown, harness.markdown_document(payload, sections))
    written = args.output + (f" and {markdown}" if markdown else "")
    print(
        f"wrote {written} ({elapsed:.1f} s; {os.cpu_count()} CPUs, 1-min load average "
        f"{load_before[0]:.1f} at start, {os.getloadavg()[0]:.1f} at end: other processes "
        "share the CPUs when it exceeds the CPU count)"
    )
    return payload


if __name__ == "__main__":
    main(sys.argv[1:])
