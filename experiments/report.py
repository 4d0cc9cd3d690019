"""Numbers in the docs, written from the runs' ``metrics.json``: ``python -m experiments.report``.

Every measured number in ``README.md`` and ``papers/*/README.md`` sits in a *report
block*, an HTML comment naming the run and the metric, followed by the text this command
writes and a closing ``<!-- /report -->``; ``papers/README.md`` describes the blocks.
Runs are named in ``papers/*/runs.yaml``; the ``metrics.json`` of each is kept as
``papers/results/NAME.json``, and ``tests/test_report.py`` fails when a doc and the
results disagree.

Commands::

    python -m experiments.report run [NAME ...]   # run the experiments, keep their metrics
    python -m experiments.report write [--check]  # rewrite the blocks (or only list stale ones)
    python -m experiments.report list             # runs, their commands, which docs use them
"""

from __future__ import annotations

import argparse
import glob
import json
import os
import re
import shutil
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass

import yaml

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
RUNS_FILES = os.path.join("papers", "*", "runs.yaml")
RESULTS_DIR = os.path.join("papers", "results")
DOC_PATTERNS = ("README.md", os.path.join("papers", "*", "README.md"))

_BLOCK = re.compile(
    r"<!-- report(?: table\n(?P<table>.*?)| (?P<value>[^<>]*?) )-->(?P<body>.*?)<!-- /report -->",
    re.S,
)


class ReportError(ValueError):
    """A report block that cannot be filled: a bad spec, an unknown run, a missing key."""


# ------------------------------------------------------------------ looking values up


def lookup(metrics: dict, key: str):
    """The value at dotted ``key`` of a nested dict (or list, by index); a key that holds
    dots itself (``"0.5"``) is matched whole, the longest match first.

    Raises:
        KeyError: no such key.
    """
    node, parts = metrics, key.split(".") if key else []
    while parts:
        for take in range(len(parts), 0, -1):
            name = ".".join(parts[:take])
            if isinstance(node, dict) and name in node:
                node, parts = node[name], parts[take:]
                break
            if isinstance(node, list) and take == 1 and name.lstrip("-").isdigit():
                if -len(node) <= int(name) < len(node):
                    node, parts = node[int(name)], parts[1:]
                    break
        else:
            raise KeyError(key)
    return node


def format_value(value, spec: str = "", scale: float = 1.0) -> str:
    """``value * scale`` formatted with ``spec`` (``.3f``, ``.0%``, ``,d``); ``None`` and
    NaN print as ``-``, strings and booleans as they are, a list as its formatted items
    joined by ``", "``."""
    if value is None or (isinstance(value, float) and value != value):
        return "-"
    if isinstance(value, bool | str):
        return str(value)
    if isinstance(value, int | float):
        return format(value * scale if scale != 1.0 else value, spec)
    if isinstance(value, list):
        return ", ".join(format_value(item, spec, scale) for item in value)
    raise ReportError(f"cannot format {value!r} as a number")


@dataclass(frozen=True)
class Reference:
    """One number: ``run``'s metric ``key``, formatted."""

    run: str | None
    key: str
    spec: str = ""
    scale: float = 1.0


def _reference(text: str, default_run: str | None) -> tuple[str | None, str]:
    run, sep, key = text.strip().partition(":")
    return (run, key) if sep else (default_run, text.strip())


def _column(text: str) -> tuple[str, str, float]:
    parts = [part.strip() for part in str(text).split("|")]
    if not 1 <= len(parts) <= 3:
        raise ReportError(f"column {text!r}: expected KEY | FORMAT | *SCALE")
    spec = parts[1] if len(parts) > 1 else ""
    scale = 1.0
    if len(parts) > 2:
        if not parts[2].startswith("*"):
            raise ReportError(f"column {text!r}: the scale is written *FACTOR")
        scale = float(parts[2][1:])
    return parts[0], spec, scale


class Results:
    """The kept ``metrics.json`` of every run, read on first use."""

    def __init__(self, directory: str):
        self.directory = directory
        self._cache: dict[str, dict] = {}

    def value(self, run: str | None, key: str):
        if not run:
            raise ReportError(f"key {key!r} names no run (write RUN:KEY or give run:)")
        if run not in self._cache:
            path = os.path.join(self.directory, f"{run}.json")
            if not os.path.exists(path):
                raise ReportError(
                    f"no results for run {run!r} ({path}); "
                    f"make them with: python -m experiments.report run {run}"
                )
            with open(path) as handle:
                self._cache[run] = json.load(handle)
        try:
            return lookup(self._cache[run], key)
        except KeyError:
            raise ReportError(f"run {run!r} has no metric {key!r}") from None

    def text(self, ref: Reference) -> str:
        return format_value(self.value(ref.run, ref.key), ref.spec, ref.scale)


# ------------------------------------------------------------------ rendering blocks


def _join(row: str, column: str) -> str:
    return ".".join(part for part in (row, column) if part)


def render_table(spec: dict, results: Results) -> str:
    """The markdown table a ``report table`` block describes (see the module docstring)."""
    if not isinstance(spec, dict) or not {"rows", "columns"} <= set(spec):
        raise ReportError("a table needs rows: and columns: mappings")
    unknown = set(spec) - {"run", "label", "rows", "columns"}
    if unknown:
        raise ReportError(f"unknown table field {sorted(unknown)[0]!r}")
    default_run = spec.get("run")
    columns = {str(header): _column(text) for header, text in spec["columns"].items()}
    lines = [
        "| " + " | ".join([str(spec.get("label", ""))] + list(columns)) + " |",
        "|" + "---|" * (len(columns) + 1),
    ]
    for label, row_text in spec["rows"].items():
        row_run, row = _reference(str(row_text or ""), default_run)
        cells = [str(label)]
        for key, fmt, scale in columns.values():
            if "{row}" in key:  # a template: the row's text fills in, run name included
                run, path = _reference(key.replace("{row}", str(row_text or "")), default_run)
            else:
                column_run, column = _reference(key, None)
                run, path = column_run or row_run, _join(row, column)
            cells.append(results.text(Reference(run, path, fmt, scale)))
        lines.append("| " + " | ".join(cells) + " |")
    return "\n" + "\n".join(lines) + "\n"


def render_value(spec: str, results: Results) -> str:
    """The text of an inline ``<!-- report RUN:KEY [*SCALE] [FORMAT] -->`` block."""
    words = spec.split()
    if not 1 <= len(words) <= 3:
        raise ReportError(f"value block {spec.strip()!r}: expected RUN:KEY [*SCALE] [FORMAT]")
    run, key = _reference(words[0], None)
    scale = 1.0
    rest = words[1:]
    if rest and rest[0].startswith("*"):
        scale = float(rest.pop(0)[1:])
    return results.text(Reference(run, key, rest[0] if rest else "", scale))


def render_document(text: str, results: Results, where: str = "") -> str:
    """``text`` with every report block's body rewritten from ``results``.

    Raises:
        ReportError: a block that cannot be filled, naming ``where`` and its line.
    """

    def fill(match: re.Match) -> str:
        line = text.count("\n", 0, match.start()) + 1
        try:
            if match.group("table") is not None:
                body = render_table(yaml.safe_load(match.group("table")), results)
            else:
                body = render_value(match.group("value"), results)
        except (ReportError, yaml.YAMLError, ValueError) as error:
            raise ReportError(f"{where}:{line}: {error}") from None
        return match.group(0)[: match.start("body") - match.start()] + body + "<!-- /report -->"

    return _BLOCK.sub(fill, text)


def references(text: str) -> set[str]:
    """The runs a document's blocks read."""
    runs = set()
    for match in _BLOCK.finditer(text):
        if match.group("table") is not None:
            spec = yaml.safe_load(match.group("table")) or {}
            if spec.get("run"):
                runs.add(spec["run"])
            rows = [str(row or "") for row in (spec.get("rows") or {}).values()]
            for item in [*rows, *(spec.get("columns") or {}).values()]:
                text = str(item or "").split("|")[0]
                for filled in (
                    [text.replace("{row}", row) for row in rows] if "{row}" in text else [text]
                ):
                    run, _ = _reference(filled, None)
                    if run:
                        runs.add(run)
        else:
            run, _ = _reference(match.group("value").split()[0], None)
            if run:
                runs.add(run)
    return runs


# ------------------------------------------------------------------ the repo's docs and runs


def documents(root: str = ROOT) -> list[str]:
    """The markdown files that may hold report blocks, relative to ``root``."""
    found = []
    for pattern in DOC_PATTERNS:
        found += sorted(glob.glob(os.path.join(root, pattern)))
    return [os.path.relpath(path, root) for path in found]


def load_runs(root: str = ROOT) -> dict[str, list[str]]:
    """``papers/*/runs.yaml``: run name -> the overrides of ``python -m experiments.run``."""
    runs: dict[str, list[str]] = {}
    for path in sorted(glob.glob(os.path.join(root, RUNS_FILES))):
        where = os.path.relpath(path, root)
        with open(path) as handle:
            declared = yaml.safe_load(handle) or {}
        for name, overrides in declared.items():
            if not isinstance(overrides, list) or not all(isinstance(o, str) for o in overrides):
                raise ReportError(f"{where}: run {name!r} must be a list of override strings")
            if name in runs:
                raise ReportError(f"{where}: run {name!r} is declared twice")
            runs[name] = overrides
    return runs


def write(root: str = ROOT, check: bool = False) -> list[str]:
    """Rewrite every document's blocks from ``papers/results``; return the documents that
    changed (with ``check``, only list them and write nothing)."""
    results = Results(os.path.join(root, RESULTS_DIR))
    stale = []
    for doc in documents(root):
        path = os.path.join(root, doc)
        with open(path) as handle:
            text = handle.read()
        new = render_document(text, results, doc)
        if new != text:
            stale.append(doc)
            if not check:
                with open(path, "w") as handle:
                    handle.write(new)
    return stale


def run(names: list[str], root: str = ROOT, python: str = sys.executable) -> None:
    """Run each named experiment into ``outputs/report/NAME`` and keep its
    ``metrics.json`` as ``papers/results/NAME.json`` (replaced only when the run succeeds)."""
    runs = load_runs(root)
    unknown = [name for name in names if name not in runs]
    if unknown:
        raise ReportError(f"unknown run {unknown[0]!r}; known: {', '.join(runs)}")
    os.makedirs(os.path.join(root, RESULTS_DIR), exist_ok=True)
    for index, name in enumerate(names or list(runs), 1):
        out = os.path.join(root, "outputs", "report", name)
        command = [python, "-m", "experiments.run", "progress=false", *runs[name]]
        command.append(f"hydra.run.dir={out}")
        print(f"[{index}/{len(names or runs)}] {name}: {' '.join(command[4:-1])}", flush=True)
        start = time.perf_counter()
        shutil.rmtree(out, ignore_errors=True)
        subprocess.run(command, cwd=root, check=True, stdout=subprocess.DEVNULL)
        target = os.path.join(root, RESULTS_DIR, f"{name}.json")
        with tempfile.NamedTemporaryFile("w", dir=os.path.dirname(target), delete=False) as tmp:
            with open(os.path.join(out, "metrics.json")) as source:
                json.dump(json.load(source), tmp, indent=2, sort_keys=True)
                tmp.write("\n")
        os.replace(tmp.name, target)
        print(f"    {time.perf_counter() - start:.0f} s -> {os.path.relpath(target, root)}")


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        prog="python -m experiments.report", description=__doc__.split("\n")[0]
    )
    commands = parser.add_subparsers(dest="command", required=True)
    run_parser = commands.add_parser("run", help="run experiments and keep their metrics")
    run_parser.add_argument("names", nargs="*", help="runs of papers/runs.yaml (default: all)")
    write_parser = commands.add_parser("write", help="rewrite the report blocks of the docs")
    write_parser.add_argument("--check", action="store_true", help="list stale docs, write nothing")
    commands.add_parser("list", help="the runs, their commands and the docs that use them")
    args = parser.parse_args(argv)
    try:
        if args.command == "run":
            run(args.names)
        elif args.command == "write":
            stale = write(check=args.check)
            verb = "stale" if args.check else "rewritten"
            print(
                "\n".join(f"{verb}: {doc}" for doc in stale) or "all report blocks are up to date"
            )
            return 1 if args.check and stale else 0
        else:
            used: dict[str, list[str]] = {}
            for doc in documents():
                with open(os.path.join(ROOT, doc)) as handle:
                    for name in references(handle.read()):
                        used.setdefault(name, []).append(doc)
            for name, overrides in load_runs().items():
                kept = os.path.exists(os.path.join(ROOT, RESULTS_DIR, f"{name}.json"))
                print(f"{name:<28} {'kept' if kept else 'MISSING':<8} {' '.join(overrides)}")
                print(f"{'':<37} used by: {', '.join(used.get(name, [])) or '-'}")
    except ReportError as error:
        sys.exit(f"jaxloc: error: {error}")
    except subprocess.CalledProcessError as error:
        sys.exit(f"jaxloc: error: the run failed (exit {error.returncode}): {' '.join(error.cmd)}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
