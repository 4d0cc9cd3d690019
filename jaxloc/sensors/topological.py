"""Topological (region) localization against a database of reference images.

Blaer & Allen (ICRA 2002). The map is a set of reference
images, each reduced to a feature (three 256-bin colour histograms of the masked omni
image) and labelled with the region (room, hallway, block of campus) it was taken in.
A query image is compared with every reference; each region scores its *best*
(smallest) distance,

    D_g(q) = min_{r : region(r) = g} d(q, f_r),                          (segment min)

the answer is the region of the smallest score, ``g* = argmin_g D_g``, and every region
whose score is within a margin of it forms the candidate set handed to a finer
localizer (10 % in the paper):

    C(q) = { g : D_g(q) <= (1 + margin) D_{g*}(q) }.

Distances are non-negative (the margin is relative). The feature may have any shape
``[...]``; ``distance(m, n)`` maps two features to a scalar, e.g.
:data:`summed_l1_distance` (the paper's L1 distance per band, summed over R, G, B)
or :data:`summed_jeffrey_divergence` (Ulrich & Nourbakhsh 2000).

Everything is written for one query and batched with ``vmap`` (or
:func:`localize_regions`, a ``lax.map`` that bounds memory); ``distance`` is a Python
callable, static under ``jit``. :func:`soft_region_distances` is the smooth
counterpart of the segment min (a soft-min with a temperature), differentiable with
respect to the query, the references and the temperature.
:func:`region_recognition_table` scores a batch of queries (a row per feature kind and
distance, :func:`jaxloc.metrics.region_recognition_summary`), and
:func:`region_recognition_ablation` does so under each condition of a paired ablation.

Example:
    >>> features = jnp.array([[[4.0, 0.0], [0.0, 4.0]], [[3.0, 1.0], [1.0, 3.0]],
    ...                       [[0.0, 4.0], [4.0, 0.0]], [[1.0, 3.0], [3.0, 1.0]]])  # [R, S, bins]
    >>> database = ReferenceDatabase.create(features, regions=jnp.array([0, 0, 1, 1]))
    >>> estimate = localize_region(jnp.array([[3.5, 0.5], [0.5, 3.5]]), database)  # one query
    >>> int(estimate.region), estimate.candidates.tolist()              # [], [G] bool
    (0, [True, False])
    >>> queries = jnp.array([[[0.5, 3.5], [3.5, 0.5]], [[2.0, 2.0], [2.0, 2.0]]])
    >>> batch = jax.jit(localize_regions, static_argnames="distance")(queries, database)
    >>> batch.region.tolist(), batch.candidates.tolist()     # the second query is ambiguous
    ([1, 0], [[False, True], [True, True]])
"""

from __future__ import annotations

import math
import numbers
from collections.abc import Callable
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
from flax import struct
from jaxtyping import Array, ArrayLike, Bool, Float, Int

from jaxloc._validation import concrete
from jaxloc.features.histograms import chi_square_distance, jeffrey_divergence, l1_distance
from jaxloc.metrics import region_recognition_summary

__all__ = [
    "ReferenceDatabase",
    "TopologicalEstimate",
    "localize_region",
    "localize_regions",
    "region_distances",
    "soft_region_distances",
    "summed_chi_square_distance",
    "summed_jeffrey_divergence",
    "summed_l1_distance",
    "summed_over_bands",
]


# --------------------------------------------------------------------------- distances


def summed_over_bands(histogram_distance: Callable) -> Callable:
    """``(m, n) -> sum_b histogram_distance(m_b, n_b)``: a per-band distance, summed.

    ``histogram_distance`` compares histograms along their last axis (as
    :func:`jaxloc.features.l1_distance`); the result sums it over every other axis, so
    ``[3, 256]`` colour histograms give the paper's sum over the R, G and B bands.
    Build these once (module level): each call makes a new function, which ``jit``
    treats as a new static argument.
    """

    def distance(m: Float[Array, "... bins"], n: Float[Array, "... bins"]) -> Float[Array, ""]:
        return jnp.sum(histogram_distance(m, n))

    name = getattr(histogram_distance, "__name__", "distance")
    distance.__name__ = f"summed_{name}"
    distance.__qualname__ = distance.__name__
    distance.__doc__ = f"``sum`` over bands of :func:`{name}` along the last axis."
    return distance


summed_l1_distance = summed_over_bands(l1_distance)
"""Blaer & Allen's metric: ``sum_b sum_k |m_bk - n_bk|`` (L1 per band, summed over bands)."""

summed_chi_square_distance = summed_over_bands(chi_square_distance)
"""``sum_b sum_k (m_bk - n_bk)^2 / (m_bk + n_bk)`` (``0 / 0 = 0``)."""

summed_jeffrey_divergence = summed_over_bands(jeffrey_divergence)
"""Jeffrey divergence per band, summed (Ulrich & Nourbakhsh's best metric)."""


# --------------------------------------------------------------------------- database


def _shape_text(shape) -> str:
    return "[" + ", ".join(str(s) for s in shape) + "]"


def _region_ids(regions, count: int) -> np.ndarray:
    array = np.asarray(regions)
    if array.dtype == np.bool_ or not (
        np.issubdtype(array.dtype, np.integer) or np.issubdtype(array.dtype, np.floating)
    ):
        raise ValueError(f"ReferenceDatabase regions must be integer region ids, got {array.dtype}")
    if array.shape != (count,):
        raise ValueError(
            f"ReferenceDatabase regions must have shape [R] = [{count}] (one region id per "
            f"reference image), got {_shape_text(array.shape)}"
        )
    if np.issubdtype(array.dtype, np.floating):
        if not np.all(np.isfinite(array)) or np.any(array != np.round(array)):
            raise ValueError("ReferenceDatabase regions must be integer region ids")
    array = array.astype(np.int64)
    if np.any(array < 0):
        bad = int(np.argmax(array < 0))
        raise ValueError(
            f"ReferenceDatabase regions must be >= 0 (region ids), got {array[bad]} at "
            f"reference {bad}"
        )
    return array


@struct.dataclass
class ReferenceDatabase:
    """Reference features grouped by region; build with :meth:`create`.

    Fields:
        features: ``[R, ...]`` one feature per reference image (e.g. ``[R, 3, 256]``
            colour histograms).
        regions: ``[R]`` int32 region id of each reference, in ``range(num_regions)``;
            every region has at least one reference.
        poses: ``[R, 3]`` where each reference was taken ``(x, y, theta)``, or ``None``
            (kept for finer localization and plots; not used for matching).
        num_regions: ``G`` (static).

    A pytree: the arrays are leaves, ``num_regions`` is static, so a database passes
    through ``jit`` as an argument and ``grad`` reaches the features.
    """

    features: Float[Array, "R ..."]
    regions: Int[Array, " R"]
    poses: Float[Array, "R 3"] | None
    num_regions: int = struct.field(pytree_node=False)

    @classmethod
    def create(
        cls,
        features: ArrayLike,
        regions: ArrayLike,
        poses: ArrayLike | None = None,
        num_regions: int | None = None,
    ) -> ReferenceDatabase:
        """Check the references and store them (features float, regions int32).

        ``num_regions`` defaults to ``max(regions) + 1``. Raises ``ValueError`` naming
        the problem: no references, non-finite or non-numeric features, region ids
        that are negative, non-integer or ``>= num_regions``, a region in
        ``range(num_regions)`` without references (a database with an empty region),
        or sizes that disagree (``regions`` ``[R]``, ``poses`` ``[R, 3]``).
        """
        features = np.asarray(features)
        if features.dtype == np.bool_ or not np.issubdtype(features.dtype, np.number):
            raise ValueError(f"ReferenceDatabase features must be numeric, got {features.dtype}")
        if np.issubdtype(features.dtype, np.complexfloating):
            raise ValueError("ReferenceDatabase features must be real, got complex values")
        if features.ndim < 1 or features.shape[0] == 0:
            raise ValueError(
                "ReferenceDatabase features is empty: a database needs at least 1 reference "
                f"image (features [R, ...], got shape {_shape_text(features.shape)})"
            )
        count = features.shape[0]
        finite = np.isfinite(features.reshape(count, -1)).all(axis=1)
        if not finite.all():
            bad = np.flatnonzero(~finite)
            raise ValueError(
                "ReferenceDatabase features must be finite: reference(s) "
                f"{bad[:5].tolist()}{' ...' if bad.size > 5 else ''} hold NaN or inf"
            )
        ids = _region_ids(regions, count)
        if num_regions is None:
            num_regions = int(ids.max()) + 1
        elif (
            isinstance(num_regions, bool)
            or not isinstance(num_regions, numbers.Integral)
            or num_regions < 1
        ):
            raise ValueError(
                f"ReferenceDatabase num_regions must be a positive integer, got {num_regions!r}"
            )
        num_regions = int(num_regions)
        if ids.max() >= num_regions:
            bad = int(np.argmax(ids >= num_regions))
            raise ValueError(
                f"ReferenceDatabase regions must be < num_regions = {num_regions}, got "
                f"{ids[bad]} at reference {bad}"
            )
        counts = np.bincount(ids, minlength=num_regions)
        if np.any(counts == 0):
            empty = np.flatnonzero(counts == 0).tolist()
            raise ValueError(
                "ReferenceDatabase is a database with an empty region: region(s) "
                f"{empty} of range(num_regions={num_regions}) have no reference images"
            )
        if poses is not None:
            poses = np.asarray(poses, dtype=np.float64)
            if poses.shape != (count, 3):
                raise ValueError(
                    f"ReferenceDatabase poses must have shape [R, 3] = [{count}, 3] (x, y, "
                    f"theta per reference), got {_shape_text(poses.shape)}"
                )
            if not np.all(np.isfinite(poses)):
                raise ValueError("ReferenceDatabase poses must be finite")
            poses = jnp.asarray(poses, jnp.float32)
        if not np.issubdtype(features.dtype, np.floating):
            features = features.astype(np.float32)
        return cls(
            features=jnp.asarray(features),
            regions=jnp.asarray(ids, jnp.int32),
            poses=poses,
            num_regions=num_regions,
        )

    @property
    def num_references(self) -> int:
        """``R``, the number of reference images."""
        return self.features.shape[0]

    @property
    def feature_shape(self) -> tuple[int, ...]:
        """The shape of one feature (``features.shape[1:]``)."""
        return tuple(self.features.shape[1:])

    def region_sizes(self) -> np.ndarray:
        """References per region, ``[G]`` (NumPy; outside ``jit``)."""
        return np.bincount(np.asarray(self.regions), minlength=self.num_regions)


class TopologicalEstimate(NamedTuple):
    """The answer for one query (a leading ``Q`` axis when batched).

    Fields:
        region: ``[]`` int32, the region of the smallest distance (ties: lowest id).
        region_distances: ``[G]`` each region's best (smallest) distance to the query.
        candidates: ``[G]`` bool, regions within ``(1 + margin)`` of the minimum (the
            answer is always one of them).
    """

    region: Int[Array, ""]
    region_distances: Float[Array, " G"]
    candidates: Bool[Array, " G"]


# --------------------------------------------------------------------------- matching


def _check_database(database) -> None:
    if not isinstance(database, ReferenceDatabase):
        raise ValueError(
            f"database must be a ReferenceDatabase (see ReferenceDatabase.create), got "
            f"{type(database).__name__}"
        )


def _check_query(query, database: ReferenceDatabase, batched: bool = False) -> Array:
    query = jnp.asarray(query)
    expected = database.feature_shape
    got = tuple(query.shape[1:]) if batched else tuple(query.shape)
    if (batched and query.ndim < 1) or got != expected:
        wanted = _shape_text(("Q", *expected) if batched else expected)
        what = "queries" if batched else "query"
        raise ValueError(
            f"{what} must have shape {wanted} (the database's feature shape), got "
            f"{_shape_text(query.shape)}"
        )
    return query


def _check_margin(margin) -> None:
    value = concrete(margin)
    if value is not None and (value.shape != () or not (math.isfinite(value) and value >= 0)):
        raise ValueError(f"margin must be a finite scalar >= 0 (relative), got {margin!r}")


def _reference_distances(query, database: ReferenceDatabase, distance: Callable) -> Array:
    """``d(query, f_r)`` for every reference, ``[R]``."""
    distances = jax.vmap(distance, in_axes=(None, 0))(query, database.features)
    if distances.shape != (database.num_references,):
        raise ValueError(
            "distance(m, n) must return a scalar for two features of shape "
            f"{_shape_text(database.feature_shape)}, got shape "
            f"{_shape_text(distances.shape[1:])} per pair"
        )
    return distances


def region_distances(
    query: Float[Array, "..."],
    database: ReferenceDatabase,
    distance: Callable = summed_l1_distance,
) -> Float[Array, " G"]:
    """Each region's best distance to the query, ``D_g = min_{r in g} d(query, f_r)``, ``[G]``.

    ``query`` has the database's feature shape; ``distance(m, n) -> []`` compares two
    features (static under ``jit``). A segment min over the references' region ids.
    """
    _check_database(database)
    query = _check_query(query, database)
    distances = _reference_distances(query, database, distance)
    return jax.ops.segment_min(distances, database.regions, num_segments=database.num_regions)


def soft_region_distances(
    query: Float[Array, "..."],
    database: ReferenceDatabase,
    temperature: float | Float[Array, ""],
    distance: Callable = summed_l1_distance,
) -> Float[Array, " G"]:
    """Smooth :func:`region_distances`: a soft-min per region, ``[G]``.

        S_g = -tau log sum_{r in g} exp(-d(query, f_r) / tau),   tau > 0,

    computed stably (the largest ``-d / tau`` of each region factored out). Bounds:
    ``D_g - tau log n_g <= S_g <= D_g`` with ``n_g`` the references of region ``g``, so
    ``tau -> 0`` recovers the segment min. Differentiable w.r.t. ``query``, the
    database's features and ``temperature`` (which may be traced or learned).
    """
    _check_database(database)
    query = _check_query(query, database)
    value = concrete(temperature)
    if value is not None and (value.shape != () or not (math.isfinite(value) and value > 0)):
        raise ValueError(f"temperature must be a finite scalar > 0, got {temperature!r}")
    distances = _reference_distances(query, database, distance)
    temperature = jnp.asarray(temperature, distances.dtype)
    scaled = -distances / temperature
    groups = database.num_regions
    peak = jax.lax.stop_gradient(jax.ops.segment_max(scaled, database.regions, num_segments=groups))
    total = jax.ops.segment_sum(
        jnp.exp(scaled - peak[database.regions]), database.regions, num_segments=groups
    )
    return -temperature * (peak + jnp.log(total))


def localize_region(
    query: Float[Array, "..."],
    database: ReferenceDatabase,
    distance: Callable = summed_l1_distance,
    margin: float | Float[Array, ""] = 0.1,
) -> TopologicalEstimate:
    """The region of the query and the candidate set within ``margin`` of the best.

    ``region = argmin_g D_g`` over :func:`region_distances` (ties go to the lowest id);
    ``candidates[g] = D_g <= (1 + margin) min_g D_g`` (distances are non-negative;
    Blaer & Allen use ``margin = 0.1``). Pure and jit-able (``distance`` static);
    batch over queries with ``jax.vmap(lambda q: localize_region(q, database))`` or
    :func:`localize_regions`.

    Example:
        >>> features = jnp.array([[[4.0, 0.0]], [[0.0, 4.0]], [[2.2, 1.8]]])   # [R, S, bins]
        >>> database = ReferenceDatabase.create(features, regions=jnp.array([0, 1, 2]))
        >>> estimate = localize_region(jnp.array([[2.0, 2.0]]), database, summed_l1_distance, 0.1)
        >>> [round(float(d), 3) for d in estimate.region_distances]     # summed L1, per region
        [4.0, 4.0, 0.4]
        >>> int(estimate.region), int(estimate.candidates.sum())        # 4 > 1.1 * 0.4
        (2, 1)
    """
    _check_margin(margin)
    scores = region_distances(query, database, distance)
    region = jnp.argmin(scores).astype(jnp.int32)
    threshold = (1.0 + jnp.asarray(margin, scores.dtype)) * scores[region]
    return TopologicalEstimate(region, scores, scores <= threshold)


def localize_regions(
    queries: Float[Array, "Q ..."],
    database: ReferenceDatabase,
    distance: Callable = summed_l1_distance,
    margin: float | Float[Array, ""] = 0.1,
    batch_size: int | None = None,
) -> TopologicalEstimate:
    """:func:`localize_region` for a batch ``[Q, ...]`` of queries (fields get a ``Q`` axis).

    ``batch_size`` (static) matches that many queries at a time (``lax.map``), which
    bounds memory to ``batch_size x R`` distance evaluations; ``None`` is one ``vmap``.
    The results do not depend on ``batch_size``.
    """
    _check_database(database)
    queries = _check_query(queries, database, batched=True)
    _check_margin(margin)
    if batch_size is not None and (
        isinstance(batch_size, bool) or not isinstance(batch_size, numbers.Integral)
    ):
        raise ValueError(f"batch_size must be a positive integer or None, got {batch_size!r}")
    if batch_size is not None and batch_size < 1:
        raise ValueError(f"batch_size must be a positive integer or None, got {batch_size!r}")

    def one(query):
        return localize_region(query, database, distance, margin)

    if batch_size is None:
        return jax.vmap(one)(queries)
    return jax.lax.map(one, queries, batch_size=int(batch_size))


# --------------------------------------------------------------------------- evaluation

_localize_regions = jax.jit(localize_regions, static_argnames=("distance", "batch_size"))


def region_recognition_table(
    queries: dict[str, Float[Array, "Q ..."]],
    databases: dict[str, ReferenceDatabase],
    truth: Int[Array, " Q"],
    distances: dict[str, Callable],
    margin: float = 0.1,
    per_region: str | None = None,
    batch_size: int | None = None,
) -> list[dict]:
    """Rows of a region-recognition study: every feature kind matched with every distance.

    For each kind of ``databases`` (in its order; ``queries[kind]`` the ``Q`` query
    features of that kind) and each distance of ``distances`` (``{label: distance}``,
    in its order), the queries are answered with :func:`localize_regions` (jitted;
    ``margin`` and ``batch_size`` as there) and scored against the true regions
    ``truth`` ``[Q]`` by :func:`jaxloc.metrics.region_recognition_summary`, with its
    per-region tables for the distance labelled ``per_region`` only. A row is
    ``{"feature": kind, "distance": label, **summary}``.

    Example:
        >>> features = jnp.array([[[4.0, 0.0]], [[0.0, 4.0]]])               # [R, 1, 2]
        >>> database = ReferenceDatabase.create(features, jnp.array([0, 1]))
        >>> queries = jnp.array([[[3.0, 1.0]], [[3.0, 1.0]]])                # [Q, 1, 2]
        >>> rows = region_recognition_table({"raw": queries}, {"raw": database},
        ...     jnp.array([0, 1]), {"l1": summed_l1_distance}, per_region="l1")
        >>> [(row["feature"], row["distance"], row["success"], row["per_region_success"])
        ...  for row in rows]
        [('raw', 'l1', 0.5, [1.0, 0.0])]

    Raises:
        ValueError: ``distances`` is empty, ``per_region`` is not one of its labels, a
            kind of ``databases`` has no ``queries``, or the queries of a kind are not
            ``Q = len(truth)``.
    """
    if not distances:
        raise ValueError("distances must hold at least one {label: distance}, got {}")
    if per_region is not None and per_region not in distances:
        raise ValueError(f"per_region must be None or one of {list(distances)}, got {per_region!r}")
    if np.ndim(truth) != 1:
        raise ValueError(f"truth must have shape [Q], got {np.shape(truth)}")
    num_queries = np.shape(truth)[0]
    for kind in databases:
        if kind not in queries:
            raise ValueError(
                f"queries must hold every kind of databases {list(databases)}, got {list(queries)}"
            )
        if np.shape(queries[kind])[:1] != (num_queries,):
            raise ValueError(
                f"queries[{kind!r}] must have Q = {num_queries} queries (as truth), got shape "
                f"{np.shape(queries[kind])}"
            )
    rows = []
    for kind, database in databases.items():
        for label, distance in distances.items():
            estimate = _localize_regions(
                queries[kind], database, distance=distance, margin=margin, batch_size=batch_size
            )
            summary = region_recognition_summary(
                estimate.region, estimate.candidates, truth, database.num_regions,
                per_region=label == per_region,
            )  # fmt: skip
            rows.append({"feature": kind, "distance": label, **summary})
    return rows


def region_recognition_ablation(
    queries: dict[str, dict[str, Float[Array, "Q ..."]]],
    databases: dict[str, ReferenceDatabase],
    truth: Int[Array, " Q"],
    distances: dict[str, Callable],
    main: str,
    margin: float = 0.1,
    batch_size: int | None = None,
) -> dict[str, list[dict]]:
    """:func:`region_recognition_table` under each condition of a paired ablation.

    ``queries`` is ``{condition: {kind: [Q, ...]}}``: the same ``Q`` queries (true
    regions ``truth``) seen under each condition. The ``main`` condition is matched with
    every distance of ``distances``, with the per-region tables of the first; the other
    conditions with the first distance alone, without them. Returns ``{condition:
    rows}`` in the order of ``queries``, each row ``{"condition": condition, **row}``.

    Example:
        >>> features = jnp.array([[[4.0, 0.0]], [[0.0, 4.0]]])               # [R, 1, 2]
        >>> database = ReferenceDatabase.create(features, jnp.array([0, 1]))
        >>> seen = {"calm": {"raw": features}, "dark": {"raw": 0.5 * features[::-1]}}
        >>> tables = region_recognition_ablation(seen, {"raw": database}, jnp.array([0, 1]),
        ...     {"l1": summed_l1_distance, "jeffrey": summed_jeffrey_divergence}, main="calm")
        >>> [(row["condition"], row["distance"], row["success"]) for row in tables["dark"]]
        [('dark', 'l1', 0.0)]
        >>> len(tables["calm"]), "confusion" in tables["calm"][0]
        (2, True)

    Raises:
        ValueError: ``main`` is not a condition of ``queries``, ``distances`` is empty, or
            from :func:`region_recognition_table`.
    """
    if main not in queries:
        raise ValueError(f"main must be one of the conditions {list(queries)}, got {main!r}")
    if not distances:
        raise ValueError("distances must hold at least one {label: distance}, got {}")
    first = next(iter(distances))
    tables = {}
    for condition, features in queries.items():
        chosen = distances if condition == main else {first: distances[first]}
        per_region = first if condition == main else None
        rows = region_recognition_table(
            features, databases, truth, chosen, margin, per_region, batch_size
        )
        tables[condition] = [{"condition": condition, **row} for row in rows]
    return tables


__all__ += ["region_recognition_ablation", "region_recognition_table"]
