"""jaxloc.sensors.region_recognition_table / region_recognition_ablation and
jaxloc.metrics.ablation_rows, against a brute-force NumPy matcher."""

import jax.numpy as jnp
import numpy as np
import pytest

from jaxloc import metrics, sensors

NUM_REGIONS, PER_REGION, QUERIES, BINS = 3, 4, 9, 6


def _brute_force(queries, references, regions, margin, distance):
    """Answers and candidate sets by loops: each region's best reference distance."""
    answers, candidates = [], []
    for query in queries:
        best = np.array(
            [min(distance(query, ref) for ref, r in zip(references, regions, strict=True) if r == g)
             for g in range(NUM_REGIONS)]
        )  # fmt: skip
        answers.append(int(np.argmin(best)))
        candidates.append(best <= (1.0 + margin) * best.min())
    return np.array(answers), np.array(candidates)


def _l1(m, n):
    return float(np.abs(m - n).sum())


def _chi_square(m, n):
    total = m + n
    return float(np.where(total > 0, (m - n) ** 2 / np.where(total > 0, total, 1.0), 0.0).sum())


@pytest.fixture(scope="module")
def study():
    rng = np.random.default_rng(3)
    references = rng.dirichlet(np.ones(BINS), size=(NUM_REGIONS * PER_REGION, 3))  # [R, 3, bins]
    regions = np.repeat(np.arange(NUM_REGIONS), PER_REGION)
    truth = rng.integers(0, NUM_REGIONS, QUERIES)
    # Each query near a reference of its region, with noise that makes some answers wrong.
    picks = [rng.choice(np.flatnonzero(regions == t)) for t in truth]
    noisy = references[picks] + rng.uniform(0.0, 0.6, size=(QUERIES, 3, BINS))
    queries = {"raw": noisy / noisy.sum(-1, keepdims=True), "sqrt": np.sqrt(noisy)}
    databases = {
        kind: sensors.ReferenceDatabase.create(
            references if kind == "raw" else np.sqrt(references), regions
        )
        for kind in queries
    }
    return references, regions, truth, queries, databases


def test_table_matches_a_brute_force_matcher(study):
    references, regions, truth, queries, databases = study
    distances = {"l1": sensors.summed_l1_distance, "chi": sensors.summed_chi_square_distance}
    rows = sensors.region_recognition_table(
        {k: jnp.asarray(v, jnp.float32) for k, v in queries.items()}, databases,
        jnp.asarray(truth), distances, margin=0.2, per_region="l1", batch_size=4,
    )  # fmt: skip
    assert [(row["feature"], row["distance"]) for row in rows] == [
        ("raw", "l1"), ("raw", "chi"), ("sqrt", "l1"), ("sqrt", "chi")
    ]  # fmt: skip
    for row in rows:
        refs = references if row["feature"] == "raw" else np.sqrt(references)
        reference_distance = _l1 if row["distance"] == "l1" else _chi_square
        answers, candidates = _brute_force(
            np.asarray(queries[row["feature"]], np.float32), refs.astype(np.float32),
            regions, 0.2, reference_distance,
        )  # fmt: skip
        expected = metrics.region_recognition_summary(
            answers, candidates, truth, NUM_REGIONS, per_region=row["distance"] == "l1"
        )
        assert {k: v for k, v in row.items() if k not in ("feature", "distance")} == expected
    assert 0 < rows[0]["successes"] < QUERIES  # the noise leaves some right and some wrong
    assert set(metrics.PER_REGION_FIELDS) <= set(rows[0]) and "confusion" not in rows[1]


def test_ablation_reads_every_condition_at_the_first_distance(study):
    _, _, truth, queries, databases = study
    seen = {"calm": queries, "dark": {k: 0.5 * v for k, v in queries.items()}}
    distances = {"l1": sensors.summed_l1_distance, "chi": sensors.summed_chi_square_distance}
    tables = sensors.region_recognition_ablation(
        seen, databases, jnp.asarray(truth), distances, main="calm", margin=0.2
    )
    assert list(tables) == ["calm", "dark"]
    for condition, features in seen.items():
        chosen = distances if condition == "calm" else {"l1": distances["l1"]}
        expected = sensors.region_recognition_table(
            features, databases, jnp.asarray(truth), chosen, 0.2,
            per_region="l1" if condition == "calm" else None,
        )  # fmt: skip
        assert tables[condition] == [{"condition": condition, **row} for row in expected]
    rows = metrics.ablation_rows(tables, "calm")
    assert rows[: len(tables["dark"])] == tables["dark"]
    main_l1 = [row for row in tables["calm"] if row["distance"] == "l1"]
    assert rows[len(tables["dark"]) :] == [
        {k: v for k, v in row.items() if k not in metrics.PER_REGION_FIELDS} for row in main_l1
    ]
    assert metrics.ablation_rows({"calm": tables["calm"]}, "calm") == []


def test_per_region_fields_are_what_the_summary_adds():
    args = ([0, 1, 1], [[1, 0], [0, 1], [1, 1]], [0, 1, 0], 2)
    full = metrics.region_recognition_summary(*args, per_region=True)
    plain = metrics.region_recognition_summary(*args, per_region=False)
    assert tuple(key for key in full if key not in plain) == metrics.PER_REGION_FIELDS


def test_bad_input_names_the_argument(study):
    _, _, truth, queries, databases = study
    truth = jnp.asarray(truth)
    l1 = {"l1": sensors.summed_l1_distance}
    table = sensors.region_recognition_table
    cases = [
        (lambda: table(queries, databases, truth, {}), r"^distances must hold at least one"),
        (lambda: table(queries, databases, truth, l1, per_region="L1"),
         r"^per_region must be None or one of \['l1'\], got 'L1'$"),
        (lambda: table({"raw": queries["raw"]}, databases, truth, l1),
         r"^queries must hold every kind of databases \['raw', 'sqrt'\], got \['raw'\]$"),
        (lambda: table(queries, databases, truth[:-1], l1),
         rf"^queries\['raw'\] must have Q = {QUERIES - 1} queries \(as truth\), got shape "),
        (lambda: table(queries, databases, truth[:, None], l1), r"^truth must have shape \[Q\]"),
        (lambda: sensors.region_recognition_ablation({"calm": queries}, databases, truth, l1,
                                                     main="dark"),
         r"^main must be one of the conditions \['calm'\], got 'dark'$"),
        (lambda: sensors.region_recognition_ablation({"calm": queries}, databases, truth, {},
                                                     main="calm"),
         r"^distances must hold at least one"),
    ]  # fmt: skip
    for call, message in cases:
        with pytest.raises(ValueError, match=message):
            call()
