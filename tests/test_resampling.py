"""Tests for jaxloc.filters.resampling.

What is checked against what:
- offspring counts over many seeds: their mean against ``M w`` and their variance
  against each scheme's closed-form variance (multinomial ``M w (1 - w)``,
  systematic ``f (1 - f)``, stratified ``sum_j p_j (1 - p_j)``, residual ``R r (1 - r)``);
- the per-draw count bounds (systematic floor/ceil, stratified between the strata a
  particle's interval contains and touches, residual at least floor), exactly, in
  int64 NumPy arithmetic on the fixed-point weights the resamplers use;
- ancestors against ``np.searchsorted``: exactly on the fixed-point weights, and on
  independent float64 weights except at certified near-ties;
- ``-inf`` particles (1e6 of them), the all ``-inf`` input, ``M != N``, jit, vmap,
  retracing and the ESS / normalisation helpers.
"""

from __future__ import annotations

import functools

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from jaxloc.filters import resampling

SCHEMES = ("multinomial", "systematic", "stratified", "residual")
SORTED_SCHEMES = ("multinomial", "systematic", "stratified")


# Jitted once: eager calls compile every primitive separately and cost seconds.
_fixed_point_weights = jax.jit(resampling._fixed_point_weights)
_normalize = jax.jit(resampling.normalize_log_weights)
_ess = jax.jit(resampling.effective_sample_size)


@functools.cache
def _jitted(name: str):
    return jax.jit(resampling.RESAMPLERS[name], static_argnums=2)


@functools.cache
def _batched(name: str):
    """Ancestors ``[K, M]`` for a batch of keys and a batch of weight vectors ``[K, N]``.

    One compilation per scheme serves the statistical tests and the vmap test.
    """
    return jax.jit(jax.vmap(resampling.RESAMPLERS[name], in_axes=(0, 0, None)), static_argnums=2)


def _counts(ancestors: np.ndarray, num_particles: int) -> np.ndarray:
    """Offspring counts ``[K, N]`` of a batch of ancestor vectors ``[K, M]``."""
    rows = np.arange(ancestors.shape[0])[:, None] * num_particles
    flat = np.bincount((ancestors + rows).ravel(), minlength=ancestors.shape[0] * num_particles)
    return flat.reshape(ancestors.shape[0], num_particles)


def _normalised(log_weights) -> np.ndarray:
    """Independent float64 normalised weights."""
    log_weights = np.asarray(log_weights, np.float64)
    weights = np.exp(log_weights - np.max(log_weights))
    return weights / weights.sum()


def _test_log_weights(num_particles: int, seed: int = 0) -> np.ndarray:
    """Log-weights with a wide dynamic range, one heavy particle and some ``-inf``."""
    rng = np.random.default_rng(seed)
    log_weights = rng.normal(0.0, 1.5, num_particles).astype(np.float32)
    log_weights[rng.choice(num_particles, num_particles // 5, replace=False)] = -np.inf
    log_weights[np.argmax(log_weights)] += 2.0
    return log_weights


def _exact_units(log_weights, num_samples: int):
    """The resamplers' fixed-point weights as int64 ``q``, ``Q = cumsum q``, ``T``, ``M``."""
    units = np.asarray(_fixed_point_weights(jnp.asarray(log_weights)), np.int64)
    cumulative = np.cumsum(units)
    return units, cumulative, int(cumulative[-1]), num_samples


def _stratum_bounds(cumulative: np.ndarray, total: int, num_samples: int):
    """Per particle: strata fully inside its interval, strata it touches (exact)."""
    upper = num_samples * cumulative
    lower = np.concatenate([[0], upper[:-1]])
    full = np.maximum(upper // total - (-(-lower // total)), 0)
    touched = np.where(upper > lower, -(-upper // total) - lower // total, 0)
    return full, touched


def _theoretical_variances(weights: np.ndarray, num_samples: int) -> dict[str, np.ndarray]:
    """Per-particle offspring-count variance of each scheme (float64, closed form)."""
    expected = num_samples * weights
    floors = np.floor(expected)
    fraction = expected - floors
    upper = np.cumsum(expected)
    lower = upper - expected
    strata = np.arange(num_samples)
    overlap = np.clip(
        np.minimum(upper[:, None], strata[None, :] + 1) - np.maximum(lower[:, None], strata),
        0.0,
        1.0,
    )
    num_residual = num_samples - floors.sum()
    residual_share = fraction / max(num_residual, 1.0)
    return {
        "multinomial": num_samples * weights * (1 - weights),
        "systematic": fraction * (1 - fraction),
        "stratified": np.sum(overlap * (1 - overlap), axis=1),
        "residual": num_residual * residual_share * (1 - residual_share),
    }


# ------------------------------------------------------------------ statistical tests

# One small shape (M != N) shared by every small test, so that each scheme compiles
# once for it (plus once batched).
SMALL_N = 24
SMALL_M = 48
NUM_SEEDS = 2000


@pytest.fixture(scope="module")
def count_samples():
    """Offspring counts ``[K, N]`` for every scheme, the float64 weights and variances."""
    log_weights = _test_log_weights(SMALL_N)
    keys = jax.random.split(jax.random.key(42), NUM_SEEDS)
    weight_batch = jnp.asarray(np.tile(log_weights, (NUM_SEEDS, 1)))
    counts = {
        name: _counts(np.asarray(_batched(name)(keys, weight_batch, SMALL_M)), SMALL_N)
        for name in SCHEMES
    }
    weights = _normalised(log_weights)
    return counts, weights, _theoretical_variances(weights, SMALL_M)


@pytest.mark.slow
@pytest.mark.parametrize("name", SCHEMES)
def test_expected_offspring_counts_are_m_times_weights(count_samples, name):
    counts, weights, variances = count_samples
    mean = counts[name].mean(axis=0)
    standard_error = np.sqrt(variances[name] / NUM_SEEDS)
    # 1e-4 absorbs the 2^-29 fixed-point rounding of the weights (M 2^-29 << 1e-4).
    np.testing.assert_array_less(np.abs(mean - SMALL_M * weights), 5 * standard_error + 1e-4)
    assert np.all(counts[name].sum(axis=1) == SMALL_M)


@pytest.mark.parametrize("name", SCHEMES)
def test_count_variance_matches_theory(count_samples, name):
    counts, _, variances = count_samples
    empirical = counts[name].var(axis=0, ddof=1)
    # Summed over particles, the sample variance of K = 2000 draws is within ~2% (1 sd).
    assert empirical.sum() == pytest.approx(variances[name].sum(), rel=0.12)


def test_variance_ordering(count_samples):
    """Systematic <= stratified, residual <= multinomial = M w (1 - w), per particle on average."""
    counts, _, variances = count_samples
    average = {name: counts[name].var(axis=0, ddof=1).mean() for name in SCHEMES}
    multinomial = variances["multinomial"].mean()
    assert average["multinomial"] == pytest.approx(multinomial, rel=0.1)
    for name in ("systematic", "stratified", "residual"):
        assert average[name] <= multinomial
        assert average[name] <= average["multinomial"]
    # f (1 - f) is the least variance of any integer count with mean M w.
    assert average["systematic"] <= min(average["stratified"], average["residual"])


def test_count_bounds_over_many_draws(count_samples):
    counts, weights, _ = count_samples
    log_weights = _test_log_weights(SMALL_N)
    units, cumulative, total, num_samples = _exact_units(log_weights, SMALL_M)
    floors = num_samples * units // total
    ceils = -(-num_samples * units // total)
    assert np.all((counts["systematic"] >= floors) & (counts["systematic"] <= ceils))
    full, touched = _stratum_bounds(cumulative, total, num_samples)
    assert np.all((counts["stratified"] >= full) & (counts["stratified"] <= touched))
    assert np.all(counts["stratified"] >= floors - 1) and np.all(counts["stratified"] <= ceils + 1)
    assert np.all(counts["residual"] >= floors)
    # The fixed-point floors agree with float64 floor(M w) for these weights.
    np.testing.assert_array_equal(floors, np.floor(num_samples * weights))
    # The stratified bounds are attained: the scheme really moves beyond floor/ceil.
    assert np.any(counts["stratified"] < floors) or np.any(counts["stratified"] > ceils)


# ------------------------------------------------------------------ exact properties


log_weight_vectors = st.lists(
    st.one_of(
        st.floats(-30.0, 5.0, width=32),
        st.just(-np.inf),
        st.just(0.0),
    ),
    min_size=SMALL_N,
    max_size=SMALL_N,
)


@pytest.mark.slow
@settings(deadline=None, max_examples=25)
@given(log_weights=log_weight_vectors, seed=st.integers(0, 2**31 - 1))
def test_properties_on_random_weights(log_weights, seed):
    num_samples = SMALL_M
    log_weights = np.asarray(log_weights, np.float32)
    units, cumulative, total, _ = _exact_units(log_weights, num_samples)
    finite = np.isfinite(log_weights)
    if not finite.any():
        assert np.all(units == units[0])  # degenerate input: uniform
    assert np.all(units[~finite] == 0) or not finite.any()
    floors = num_samples * units // total
    ceils = -(-num_samples * units // total)
    full, touched = _stratum_bounds(cumulative, total, num_samples)
    key = jax.random.key(seed)
    for name in SCHEMES:
        ancestors = np.asarray(_jitted(name)(key, jnp.asarray(log_weights), num_samples))
        assert ancestors.shape == (num_samples,) and ancestors.dtype == np.int32
        assert np.all((ancestors >= 0) & (ancestors < SMALL_N))
        assert np.all(units[ancestors] > 0), name  # never a -inf (or vanishing) particle
        counts = np.bincount(ancestors, minlength=SMALL_N)
        if name in SORTED_SCHEMES:
            assert np.all(np.diff(ancestors) >= 0), name
        if name == "systematic":
            assert np.all((counts >= floors) & (counts <= ceils))
        if name == "stratified":
            assert np.all((counts >= full) & (counts <= touched))
        if name == "residual":
            assert np.all(counts >= floors)


def test_fixed_point_weights_match_float64():
    for log_weights in (_test_log_weights(1000), np.zeros(7, np.float32)):
        units = np.asarray(_fixed_point_weights(jnp.asarray(log_weights)), np.float64)
        weights = _normalised(log_weights)
        np.testing.assert_allclose(units / units.sum(), weights, rtol=1e-6, atol=2**-29)


def test_uniform_weights_give_exact_copies():
    """Equal weights and M = 2 N: systematic, stratified and residual copy each twice."""
    for log_weights in (np.zeros(SMALL_N, np.float32), np.full(SMALL_N, -np.inf)):
        for name in ("systematic", "stratified", "residual"):
            ancestors = _jitted(name)(jax.random.key(3), jnp.asarray(log_weights), SMALL_M)
            counts = np.bincount(np.asarray(ancestors), minlength=SMALL_N)
            np.testing.assert_array_equal(counts, SMALL_M // SMALL_N, err_msg=name)


# ------------------------------------------------------------------ NumPy references

REFERENCE_PARTICLES = 1500
REFERENCE_SAMPLES = 1000  # M < N here; the property test has M > N


@pytest.fixture(scope="module")
def reference_case():
    log_weights = _test_log_weights(REFERENCE_PARTICLES, seed=1)
    rng = np.random.default_rng(7)
    uniform = np.float32(rng.random())
    strata = rng.random(REFERENCE_SAMPLES).astype(np.float32)
    sorted_uniforms = np.sort(rng.random(REFERENCE_SAMPLES)).astype(np.float32)
    return log_weights, uniform, strata, sorted_uniforms


@functools.cache
def _jitted_from_uniforms(name: str):
    function = {
        "systematic": resampling._systematic_from_uniform,
        "stratified": resampling._stratified_from_uniform,
        "multinomial": resampling._multinomial_from_sorted_uniforms,
    }[name]
    return jax.jit(function, static_argnums=2)


def _run_from_uniforms(name, uniforms, log_weights, num_samples):
    jitted = _jitted_from_uniforms(name)
    return np.asarray(jitted(jnp.asarray(uniforms), jnp.asarray(log_weights), num_samples))


def _offsets_in_units(uniforms, total: int) -> np.ndarray:
    return np.asarray(resampling._uniform_to_units(jnp.asarray(uniforms), jnp.int32(total)))


@pytest.mark.parametrize("name", ["systematic", "stratified", "multinomial"])
def test_ancestors_equal_searchsorted_on_fixed_point_weights(reference_case, name):
    """Exact: the O(N) merge equals np.searchsorted in int64 on the same integer points."""
    log_weights, uniform, strata, sorted_uniforms = reference_case
    num_samples = REFERENCE_SAMPLES
    _, cumulative, total, _ = _exact_units(log_weights, num_samples)
    slots = np.arange(num_samples, dtype=np.int64)
    # Points and boundaries in units of 1 / (M T): u_j = (j T + V_j) / (M T), C_i = M Q_i / (M T).
    if name == "systematic":
        uniforms = uniform
        points = slots * total + _offsets_in_units(uniform, total)
        boundaries = num_samples * cumulative
    elif name == "stratified":
        uniforms = strata
        points = slots * total + _offsets_in_units(strata, total)
        boundaries = num_samples * cumulative
    else:  # points in units of 1 / T
        uniforms = sorted_uniforms
        points, boundaries = _offsets_in_units(sorted_uniforms, total), cumulative
    expected = np.searchsorted(boundaries, points, side="right")
    ancestors = _run_from_uniforms(name, uniforms, log_weights, num_samples)
    np.testing.assert_array_equal(ancestors, expected)


@pytest.mark.parametrize("name", ["systematic", "stratified", "multinomial"])
def test_ancestors_equal_float64_searchsorted(reference_case, name):
    """Against independent float64 weights: equal except where a point is within 1e-6 of a
    cumulative weight (a near-tie that float32 or the 2^-29 rounding may resolve differently)."""
    log_weights, uniform, strata, sorted_uniforms = reference_case
    num_samples = REFERENCE_SAMPLES
    slots = np.arange(num_samples)
    uniforms, points = {
        "systematic": (uniform, (slots + np.float64(uniform)) / num_samples),
        "stratified": (strata, (slots + strata.astype(np.float64)) / num_samples),
        "multinomial": (sorted_uniforms, sorted_uniforms.astype(np.float64)),
    }[name]
    cdf = np.cumsum(_normalised(log_weights))
    expected = np.searchsorted(cdf, points, side="right")
    ancestors = _run_from_uniforms(name, uniforms, log_weights, num_samples)
    distance = np.min(np.abs(points[:, None] - cdf[None, :]), axis=1)
    near_tie = distance < 1e-6
    np.testing.assert_array_equal(ancestors[~near_tie], expected[~near_tie])
    assert near_tie.mean() < 0.01


# ------------------------------------------------------------------ -inf and degenerate input


@pytest.fixture(scope="module")
def million_half_dead():
    """1e6 log-weights with a wide range; every other one (plus a random tail) is -inf."""
    rng = np.random.default_rng(5)
    num_particles = 10**6
    log_weights = rng.normal(0.0, 4.0, num_particles).astype(np.float32)
    log_weights[::2] = -np.inf
    log_weights[-1000:] = -np.inf  # the last particles are dead: no index may run off the end
    return log_weights


@pytest.mark.slow
@pytest.mark.parametrize("name", SCHEMES)
def test_million_particles_half_minus_inf(million_half_dead, name):
    log_weights = million_half_dead
    num_samples = log_weights.shape[0]
    ancestors = np.asarray(_jitted(name)(jax.random.key(11), jnp.asarray(log_weights), num_samples))
    assert np.all((ancestors >= 0) & (ancestors < num_samples))
    assert np.all(np.isfinite(log_weights[ancestors]))
    # The exact count bounds still hold at this size (int64 reference).
    units, cumulative, total, _ = _exact_units(log_weights, num_samples)
    counts = np.bincount(ancestors, minlength=num_samples)
    floors = num_samples * units // total
    if name == "systematic":
        assert np.all((counts >= floors) & (counts <= -(-num_samples * units // total)))
    if name == "stratified":
        full, touched = _stratum_bounds(cumulative, total, num_samples)
        assert np.all((counts >= full) & (counts <= touched))
    if name == "residual":
        assert np.all(counts >= floors)


def test_all_minus_inf_is_uniform_and_finite():
    num_particles, num_samples = SMALL_N, SMALL_M
    log_weights = jnp.full(num_particles, -jnp.inf, dtype=jnp.float32)  # not weak-typed
    for name in SCHEMES:
        ancestors = np.asarray(_jitted(name)(jax.random.key(0), log_weights, num_samples))
        assert np.all((ancestors >= 0) & (ancestors < num_particles)), name
    normalized, log_normalizer = _normalize(log_weights)
    np.testing.assert_allclose(normalized, -np.log(num_particles), rtol=1e-6)
    assert log_normalizer == -np.inf
    gradient = jax.jit(jax.grad(lambda x: resampling.normalize_log_weights(x)[0].sum()))
    assert np.all(np.isfinite(gradient(log_weights)))
    assert _ess(log_weights) == 0.0


@pytest.mark.parametrize("num_particles, num_samples", [(1, 3), (10, 1)])
def test_edge_sizes(num_particles, num_samples):
    """A single particle, a single sample (M < N and M > N are covered above)."""
    log_weights = np.zeros(1, np.float32) if num_particles == 1 else _test_log_weights(10, seed=2)
    for name in SCHEMES:
        ancestors = _jitted(name)(jax.random.key(1), jnp.asarray(log_weights), num_samples)
        ancestors = np.asarray(ancestors)
        assert ancestors.shape == (num_samples,)
        assert np.all(np.isfinite(log_weights[ancestors])), name


# ------------------------------------------------------------------ jit, vmap, retracing


@pytest.mark.parametrize("name", SCHEMES)
def test_jit_equals_eager_and_vmap_equals_loop(name):
    log_weights = jnp.asarray(_test_log_weights(SMALL_N, seed=3))
    other = jnp.roll(log_weights, 4)
    keys = jax.random.split(jax.random.key(9), NUM_SEEDS)
    jitted = [
        np.asarray(_jitted(name)(keys[i], weights, SMALL_M))
        for i, weights in enumerate([log_weights, other, log_weights])
    ]
    if name != "multinomial":  # eager compiles ~70 primitives (~3 s); residual runs its merge
        eager = np.asarray(resampling.RESAMPLERS[name](keys[0], log_weights, SMALL_M))
        np.testing.assert_array_equal(jitted[0], eager)
    # vmap over keys and weight vectors at once: each row equals its own call.
    weight_batch = jnp.tile(log_weights, (NUM_SEEDS, 1)).at[1].set(other)
    batched = np.asarray(_batched(name)(keys, weight_batch, SMALL_M))
    for row in range(3):
        np.testing.assert_array_equal(batched[row], jitted[row])


def test_no_retrace_with_same_shapes():
    traces = []

    def counted(key, log_weights):
        traces.append(None)
        return resampling.systematic(key, log_weights, SMALL_M)

    jitted = jax.jit(counted)
    for seed in range(3):
        log_weights = jnp.asarray(_test_log_weights(SMALL_N, seed=seed))
        jitted(jax.random.key(seed), log_weights).block_until_ready()
    assert len(traces) == 1


# ------------------------------------------------------------------ helpers and registry


def test_effective_sample_size_against_numpy():
    log_weights = _test_log_weights(200, seed=4)
    weights = _normalised(log_weights)
    expected = 1.0 / np.sum(weights**2)
    assert float(_ess(jnp.asarray(log_weights))) == pytest.approx(expected, rel=1e-5)
    shifted = log_weights + np.float32(500.0)  # unnormalised, far outside exp's range
    expected_shifted = 1.0 / np.sum(_normalised(shifted) ** 2)
    ess_shifted = float(_ess(jnp.asarray(shifted)))
    assert ess_shifted == pytest.approx(expected_shifted, rel=1e-5)
    assert float(_ess(jnp.zeros(200))) == pytest.approx(200.0)
    one_hot = jnp.full(200, -jnp.inf, dtype=jnp.float32).at[3].set(0.0)
    assert float(_ess(one_hot)) == pytest.approx(1.0)


def test_normalize_log_weights_against_numpy():
    log_weights = _test_log_weights(SMALL_N, seed=6) + np.float32(40.0)
    normalized, log_normalizer = _normalize(jnp.asarray(log_weights))
    finite = np.isfinite(log_weights)
    reference_normalizer = np.log(np.sum(np.exp(log_weights[finite].astype(np.float64))))
    assert float(log_normalizer) == pytest.approx(reference_normalizer, rel=1e-6)
    weights = np.exp(np.asarray(normalized))
    np.testing.assert_allclose(weights, _normalised(log_weights), rtol=1e-5, atol=1e-12)
    assert np.all(np.asarray(normalized)[~finite] == -np.inf)


def test_offspring_counts():
    counts = resampling.offspring_counts(jnp.array([0, 0, 2, 3, 3, 3]), 5)
    np.testing.assert_array_equal(counts, [2, 0, 1, 3, 0])


def test_registry_and_get_resampler():
    assert set(resampling.RESAMPLERS) == set(SCHEMES)
    for name in SCHEMES:
        assert resampling.get_resampler(name) is getattr(resampling, name)
    with pytest.raises(ValueError, match="multinomial, residual, stratified, systematic"):
        resampling.get_resampler("sytematic")


def test_invalid_arguments_raise_value_error():
    log_weights = jnp.zeros(4)
    with pytest.raises(ValueError, match="static Python int"):
        jax.jit(resampling.systematic)(jax.random.key(0), log_weights, 4)
    with pytest.raises(ValueError, match="num_samples"):
        resampling.systematic(jax.random.key(0), log_weights, 0)
    with pytest.raises(ValueError, match=r"shape \[N\]"):
        resampling.stratified(jax.random.key(0), jnp.zeros((2, 3)), 4)
