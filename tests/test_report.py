"""experiments.report: the docs' numbers are written from the kept metrics, and agree with them."""

import json
import os
import re
import textwrap

import pytest
import yaml

from experiments import report

METRICS = {
    "corridor_rmse_m": {"odometry": 1.0384, "laser": 0.46249},
    "displacement": {
        "by_distance": {
            "0.5": {"rms_accepted_m": 0.0812, "accepted_fraction": 0.953},
            "1.0": {"rms_accepted_m": None, "accepted_fraction": 0.0},
        }
    },
    "per_run": [0.25, 0.5],
    "converged": True,
}

DOC = """# A paper

The laser alone: <!-- report toy:corridor_rmse_m.laser .3f -->OLD<!-- /report --> m RMS,
<!-- report toy:corridor_rmse_m.laser *1000 .0f -->?<!-- /report --> mm; run 2:
<!-- report toy:per_run.1 -->x<!-- /report -->,
all: <!-- report toy:per_run .2f --><!-- /report -->.

<!-- report table
run: toy
label: distance
rows:
  0.5 m: displacement.by_distance.0.5
  1.0 m: displacement.by_distance.1.0
columns:
  RMS (m): rms_accepted_m | .3f
  accepted: accepted_fraction | .0%
-->
stale table
<!-- /report -->

<!-- report table
rows:
  toy: toy:corridor_rmse_m
  other: other:corridor_rmse_m
columns:
  odometry (mm): odometry | ,.0f | *1000
-->
<!-- /report -->

<!-- report table
label: run
rows: {toy: toy, other: other}
columns: {templated: "{row}:corridor_rmse_m.odometry | .1f"}
-->
<!-- /report -->
"""

EXPECTED = """# A paper

The laser alone: <!-- report toy:corridor_rmse_m.laser .3f -->0.462<!-- /report --> m RMS,
<!-- report toy:corridor_rmse_m.laser *1000 .0f -->462<!-- /report --> mm; run 2:
<!-- report toy:per_run.1 -->0.5<!-- /report -->,
all: <!-- report toy:per_run .2f -->0.25, 0.50<!-- /report -->.

<!-- report table
run: toy
label: distance
rows:
  0.5 m: displacement.by_distance.0.5
  1.0 m: displacement.by_distance.1.0
columns:
  RMS (m): rms_accepted_m | .3f
  accepted: accepted_fraction | .0%
-->
| distance | RMS (m) | accepted |
|---|---|---|
| 0.5 m | 0.081 | 95% |
| 1.0 m | - | 0% |
<!-- /report -->

<!-- report table
rows:
  toy: toy:corridor_rmse_m
  other: other:corridor_rmse_m
columns:
  odometry (mm): odometry | ,.0f | *1000
-->
|  | odometry (mm) |
|---|---|
| toy | 1,038 |
| other | 2,000 |
<!-- /report -->

<!-- report table
label: run
rows: {toy: toy, other: other}
columns: {templated: "{row}:corridor_rmse_m.odometry | .1f"}
-->
| run | templated |
|---|---|
| toy | 1.0 |
| other | 2.0 |
<!-- /report -->
"""


@pytest.fixture
def repo(tmp_path):
    (tmp_path / "papers" / "toy").mkdir(parents=True)
    (tmp_path / "papers" / "results").mkdir()
    (tmp_path / "papers" / "toy" / "runs.yaml").write_text("toy: [experiment=toy]\n")
    (tmp_path / "papers" / "results" / "runs.yaml").write_text("other: [experiment=o]\n")
    (tmp_path / "papers" / "results" / "toy.json").write_text(json.dumps(METRICS))
    (tmp_path / "papers" / "results" / "other.json").write_text(
        json.dumps({"corridor_rmse_m": {"odometry": 2.0}})
    )
    (tmp_path / "papers" / "toy" / "README.md").write_text(DOC)
    (tmp_path / "README.md").write_text("No blocks here.\n")
    return tmp_path


def test_write_fills_values_and_tables_exactly(repo):
    assert report.write(str(repo), check=True) == [os.path.join("papers", "toy", "README.md")]
    assert (repo / "papers" / "toy" / "README.md").read_text() == DOC  # check writes nothing
    assert report.write(str(repo)) == [os.path.join("papers", "toy", "README.md")]
    assert (repo / "papers" / "toy" / "README.md").read_text() == EXPECTED
    assert report.write(str(repo), check=True) == []  # idempotent


def test_a_changed_metric_makes_the_doc_stale(repo):
    report.write(str(repo))
    changed = dict(METRICS, corridor_rmse_m={"odometry": 1.0384, "laser": 0.4420})
    (repo / "papers" / "results" / "toy.json").write_text(json.dumps(changed))
    assert report.write(str(repo), check=True) == [os.path.join("papers", "toy", "README.md")]
    report.write(str(repo))
    assert "-->0.442<!-- /report --> m RMS" in (repo / "papers" / "toy" / "README.md").read_text()


def test_runs_are_read_from_every_paper_and_declared_once(repo):
    assert report.load_runs(str(repo)) == {"other": ["experiment=o"], "toy": ["experiment=toy"]}
    (repo / "papers" / "results" / "runs.yaml").write_text("toy: [experiment=again]\n")
    with pytest.raises(report.ReportError, match="run 'toy' is declared twice"):
        report.load_runs(str(repo))


def test_lookup_matches_keys_holding_dots_and_list_indices():
    assert report.lookup(METRICS, "displacement.by_distance.0.5.rms_accepted_m") == 0.0812
    assert report.lookup(METRICS, "per_run.0") == 0.25
    assert report.lookup(METRICS, "converged") is True
    assert report.lookup({"d": {"0": {"5": "short"}, "0.5": "long"}}, "d.0.5") == "long"
    with pytest.raises(KeyError):
        report.lookup(METRICS, "displacement.by_distance.0.7")
    with pytest.raises(KeyError):
        report.lookup(METRICS, "per_run.2")


@pytest.mark.parametrize(
    ("block", "message"),
    [
        (
            "<!-- report toy:nothing.here .3f -->x<!-- /report -->",
            "run 'toy' has no metric 'nothing.here'",
        ),
        ("<!-- report ghost:a .3f -->x<!-- /report -->", "no results for run 'ghost'"),
        ("<!-- report corridor_rmse_m.laser -->x<!-- /report -->", "names no run"),
        (
            "<!-- report table\nrun: toy\nrows: {a: b}\n-->\n<!-- /report -->",
            "needs rows: and columns:",
        ),
        (
            "<!-- report table\nrun: toy\nrows: {a: per_run}\ncolumns: {c: '0 | .1f | 2'}\n-->\n"
            "<!-- /report -->",
            "the scale is written *FACTOR",
        ),
    ],
)
def test_bad_blocks_name_the_file_line_and_problem(repo, block, message):
    results = report.Results(str(repo / "papers" / "results"))
    with pytest.raises(report.ReportError, match="doc.md:3: ") as error:
        report.render_document("a\nb\n" + block, results, "doc.md")
    assert message in str(error.value)


def test_the_repos_docs_agree_with_the_kept_results():
    """Every report block in README.md and papers/ reads a run of papers/runs.yaml, and its
    text is what `python -m experiments.report write` gives from papers/results."""
    runs = report.load_runs()
    for doc in report.documents():
        with open(os.path.join(report.ROOT, doc)) as handle:
            unknown = report.references(handle.read()) - set(runs)
        assert not unknown, f"{doc} reads runs no {report.RUNS_FILES} declares: {sorted(unknown)}"
    assert report.write(check=True) == [], "run: python -m experiments.report write"


def test_references_name_every_run_a_doc_reads_templates_filled_in():
    assert report.references(DOC) == {"toy", "other"}
    templated = (
        "<!-- report table\nrows: {a: x, b: y}\ncolumns: {c: 'run_{row}:k'}\n-->\n<!-- /report -->"
    )
    assert report.references(templated) == {"run_x", "run_y"}


def test_the_block_examples_of_papers_readme_render_from_the_kept_results():
    """The format that papers/README.md documents is the one ``write`` reads."""
    with open(os.path.join(report.ROOT, "papers", "README.md")) as handle:
        text = handle.read()
    value = re.search(r"`<!-- report (\S+ \S+) -->`", text).group(1)
    table = re.search(r"```\n +<!-- report table\n(.*?) +-->\n +```", text, re.S).group(1)
    table = textwrap.dedent(table)
    results = report.Results(os.path.join(report.ROOT, report.RESULTS_DIR))
    with open(os.path.join(report.ROOT, report.RESULTS_DIR, "olszewski.json")) as handle:
        kept = json.load(handle)
    assert value == "olszewski:corridor_rmse_m.laser .3f"
    assert report.render_value(value, results) == f"{kept['corridor_rmse_m']['laser']:.3f}"
    rendered = report.render_table(yaml.safe_load(table), results)
    assert rendered.count("\n|") == 4  # header, rule and the two rows
    assert "papers/README.md" not in report.documents()  # its examples are not blocks
