"""Anchor-free localization of a sensor network from noisy pairwise ranges with robust
quadrilaterals (Moore, Leonard, Rus and Teller, "Robust distributed network localization
with noisy range measurements", SenSys 2004).

Every node ``i`` is the centre of a *cluster*: itself and its one-hop neighbours, with the
ranges measured among them. The three phases:

* **Phase I, cluster localization.** The cluster's robust quads (four nodes, the six
  ranges measured, all four sub-triangles robust: ``b sin^2(theta) > d_min``, see
  :mod:`jaxloc.solvers.quads`) are linked when they share three nodes. From the most
  robust quad of the centre's largest linked component (its local coordinates:
  :func:`~jaxloc.solvers.quads.quad_coordinates`), a breadth-first search over the
  links trilaterates each new node from the three nodes it shares with a quad already
  reached (Gauss-Newton on the three ranges, started from the two-range solution nearer
  the third: a linear solve compounds the errors along the chain).
* **Phase II, refinement** (optional, ``refine_iterations > 0``): Levenberg-Marquardt
  on ``sum (||p_a - p_b|| - d_ab)^2`` over every measured range between the cluster's
  localized nodes. It shrinks the noise but cannot undo a flip.
* **Phase III, registration.** Two neighbouring clusters are linked when they share at
  least three localized nodes among which three form a robust triangle; a
  breadth-first search from the cluster that localized the most nodes registers each
  reached cluster into its parent's frame (rotation, translation and reflection:
  :func:`~jaxloc.solvers.quads.register_points` on the shared nodes), composing the
  motions back to the root. A node's position is its own cluster's estimate of it, in
  the root's frame; a node whose cluster is not reached is not localized.

The graph searches, whose shapes depend on the measurements, run on the host
(:func:`plan_network`, NumPy); the numbers (trilateration, refinement, registration) are
one pure, fixed-size JAX function of the plan (:func:`localize_network`): ``jit`` it, and
``vmap`` it over networks whose plans :func:`stack_plans` padded to one size.

Without the robustness test (``d_min = 0``: every non-degenerate quad) the same search is
plain chained trilateration, whose flips the paper's comparison shows.

Example:
    >>> rng = np.random.default_rng(0)
    >>> truth = rng.uniform(0.0, 10.0, (30, 2))
    >>> distances = np.linalg.norm(truth[:, None] - truth[None], axis=-1)
    >>> measured = (distances < 6.0) & ~np.eye(30, dtype=bool)
    >>> plan = plan_network(distances, measured, d_min=0.03)
    >>> fix = jax.jit(localize_network)(plan)
    >>> errors = aligned_errors(fix.positions, truth, fix.localized)
    >>> int(fix.localized.sum()), bool(errors.max() < 1e-3)
    (30, True)
"""

from __future__ import annotations

import collections
import itertools
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Bool, Float, Int

from jaxloc._validation import static_int, static_number
from jaxloc.solvers.quads import quad_coordinates, register_points, triangle_robustness
from jaxloc.solvers.ranges import range_fix, third_anchor_solution, two_range_fix

__all__ = [
    "NetworkFix",
    "NetworkPlan",
    "aligned_errors",
    "aligned_positions",
    "localize_network",
    "plan_network",
    "refine_positions",
    "stack_plans",
]


class NetworkPlan(NamedTuple):
    """The host-side searches of :func:`plan_network` for a network of ``N`` nodes, each
    cluster padded to ``C`` slots (slot 0 its centre), ``S`` trilateration steps and
    ``K`` shared nodes per cluster link. Arrays are NumPy; :func:`stack_plans` adds a
    leading network axis.

    Fields:
        members: ``[N, C]`` int, the node in each slot of each cluster (-1: padding).
        distances: ``[N, C, C]`` measured ranges between the slots (0 where none).
        measured: ``[N, C, C]`` bool, which ranges were measured.
        seed: ``[N, 4]`` int, the slots of each cluster's seed quad.
        steps: ``[N, S, 4]`` int, the breadth-first trilaterations: the new slot, then
            the three slots it is fixed from.
        step_valid: ``[N, S]`` bool (padding steps are false).
        localized: ``[N, C]`` bool, the slots Phase I localizes.
        order: ``[N]`` int, the clusters in breadth-first order from the root (the
            reached ones first, then -1).
        parent: ``[N]`` int, each cluster's parent in that search (-1: the root, or not
            reached).
        shared: ``[N, K, 2]`` int, the slots of the nodes a cluster shares with its
            parent: in the cluster, then in the parent.
        shared_valid: ``[N, K]`` bool.
        node_localized: ``[N]`` bool, the nodes whose position the plan gives (their
            own cluster localizes them and is reached).
    """

    members: Int[np.ndarray, "N C"]
    distances: Float[np.ndarray, "N C C"]
    measured: Bool[np.ndarray, "N C C"]
    seed: Int[np.ndarray, "N 4"]
    steps: Int[np.ndarray, "N S 4"]
    step_valid: Bool[np.ndarray, "N S"]
    localized: Bool[np.ndarray, "N C"]
    order: Int[np.ndarray, "N"]
    parent: Int[np.ndarray, "N"]
    shared: Int[np.ndarray, "N K 2"]
    shared_valid: Bool[np.ndarray, "N K"]
    node_localized: Bool[np.ndarray, "N"]


class NetworkFix(NamedTuple):
    """The positions of :func:`localize_network`.

    Fields:
        positions: ``[N, 2]`` in the root cluster's frame (0 where not localized).
        localized: ``[N]`` bool.
        cluster_positions: ``[N, C, 2]`` each cluster's local coordinates of its slots
            (after Phase II when it runs; 0 where not localized).
    """

    positions: Float[Array, "N 2"]
    localized: Bool[Array, "N"]
    cluster_positions: Float[Array, "N C 2"]


# ------------------------------------------------------------------ host-side searches

_robustness = jax.jit(triangle_robustness)  # one program per network size


def _check_ranges(distances, measured) -> tuple[np.ndarray, np.ndarray]:
    d = np.asarray(distances, dtype=np.float64)
    m = np.asarray(measured, dtype=bool)
    if d.ndim != 2 or d.shape[0] != d.shape[1] or d.shape[0] < 4:
        raise ValueError(f"distances must be a square [N, N] matrix, N >= 4, got {d.shape}")
    if m.shape != d.shape:
        raise ValueError(f"measured must have the shape of distances {d.shape}, got {m.shape}")
    m = m & m.T & ~np.eye(len(d), dtype=bool)
    bad = m & ~(np.isfinite(d) & (d >= 0))
    if bad.any():
        a, b = np.argwhere(bad)[0]
        raise ValueError(f"distances[{a}, {b}] is measured but not a finite range: {d[a, b]}")
    if not np.allclose(np.where(m, d, 0.0), np.where(m, d, 0.0).T):
        raise ValueError("distances must be symmetric where measured (one range per pair)")
    return np.where(m, d, 0.0), m


def _triangle_table(d: np.ndarray, m: np.ndarray, d_min: float) -> np.ndarray:
    """``[N, N, N]`` robustness ``b sin^2(theta)`` of every measured triangle (-1 where a
    side is not measured), from :func:`~jaxloc.solvers.quads.triangle_robustness`."""
    ab, bc, ca = d[:, :, None], d[None, :, :], d.T[:, None, :]
    value = np.asarray(_robustness(ab, bc, ca), dtype=np.float64)
    sides = m[:, :, None] & m[None, :, :] & m.T[:, None, :]
    return np.where(sides, value, -1.0)


def _cluster_search(members: np.ndarray, table: np.ndarray, d_min: float):
    """Phase I's search in one cluster: (seed quad, steps, localized slots) in slots."""
    count = len(members)
    if count < 4:
        return None
    quads = np.asarray(list(itertools.combinations(range(count), 4)), dtype=np.int64)
    nodes = members[quads]  # [Q, 4]
    score = np.full(len(quads), np.inf)
    for i, j, k in itertools.combinations(range(4), 3):
        score = np.minimum(score, table[nodes[:, i], nodes[:, j], nodes[:, k]])
    keep = score > d_min
    quads, score = quads[keep], score[keep]
    if len(quads) == 0:
        return None
    by_triple = collections.defaultdict(list)
    for q, quad in enumerate(quads.tolist()):
        for triple in itertools.combinations(quad, 3):
            by_triple[triple].append(q)

    def search(start: int):
        """Breadth-first from quad ``start``: the quads reached, steps and slots."""
        seen, queue = {start}, collections.deque([start])
        known = set(quads[start].tolist())
        steps = []
        while queue:
            quad = quads[queue.popleft()].tolist()
            for triple in itertools.combinations(quad, 3):
                for other in by_triple[triple]:
                    if other in seen:
                        continue
                    seen.add(other)
                    queue.append(other)
                    (new,) = set(quads[other].tolist()) - set(triple)
                    if new not in known:
                        known.add(new)
                        steps.append((new, *triple))
        return seen, steps, known

    # The largest component that holds the centre (slot 0), seeded at its most robust quad.
    best, unvisited = None, set(range(len(quads)))
    for q in np.argsort(-score, kind="stable").tolist():
        if q not in unvisited:
            continue
        seen, steps, known = search(q)
        unvisited -= seen
        if 0 in known and (best is None or len(known) > len(best[2])):
            best = (quads[q].tolist(), steps, known)
    return best


def plan_network(
    distances: Float[np.ndarray, "N N"],
    measured: Bool[np.ndarray, "N N"],
    d_min: float,
) -> NetworkPlan:
    """The searches of Phases I and III (module doc) on the host.

    Args:
        distances: ``[N, N]`` measured ranges, symmetric where measured (one range per
            pair of nodes).
        measured: ``[N, N]`` bool, the pairs with a range (symmetric; the diagonal is
            ignored).
        d_min: the robust-triangle threshold, ``3 sigma_d`` in the paper (the ranges'
            unit); 0 accepts every non-degenerate quad (plain chained trilateration).

    Returns:
        A :class:`NetworkPlan`; :func:`localize_network` computes its positions.

    The robustness of every measured triangle is computed at once, an ``[N, N, N]``
    table: about ``N^3 * 13`` bytes, 13 MB for 100 nodes and 13 GB for 1,000.

    Raises:
        ValueError: a shape, a measured range that is negative or not finite, ranges
            that are not symmetric, or ``d_min < 0``.
    """
    d_min = static_number("d_min", d_min, low=0.0)
    d, m = _check_ranges(distances, measured)
    n = len(d)
    table = _triangle_table(d, m, d_min)
    robust_triangle = table > d_min

    clusters = [np.concatenate([[i], np.flatnonzero(m[i])]) for i in range(n)]
    searches = [_cluster_search(c, table, d_min) for c in clusters]
    width = max(len(c) for c in clusters)
    length = max([len(s[1]) for s in searches if s is not None] + [1])
    members = np.full((n, width), -1, np.int64)
    seed = np.tile(np.arange(4), (n, 1))
    steps = np.zeros((n, length, 4), np.int64)
    step_valid = np.zeros((n, length), bool)
    localized = np.zeros((n, width), bool)
    for i, (cluster, found) in enumerate(zip(clusters, searches, strict=True)):
        members[i, : len(cluster)] = cluster
        if found is None:
            continue
        seed[i] = found[0]
        if found[1]:
            steps[i, : len(found[1])] = found[1]
            step_valid[i, : len(found[1])] = True
        localized[i, sorted(found[2])] = True
    safe = np.maximum(members, 0)
    local_m = m[safe[:, :, None], safe[:, None, :]] & (members >= 0)[:, :, None]
    local_m &= (members >= 0)[:, None, :]
    local_d = np.where(local_m, d[safe[:, :, None], safe[:, None, :]], 0.0)

    # Phase III: the links between neighbouring clusters, and the search from the root.
    known = [set(members[i][localized[i]].tolist()) for i in range(n)]
    usable = localized[:, 0]
    links: dict[int, list[int]] = {i: [] for i in range(n)}
    for i in range(n):
        for j in np.flatnonzero(m[i]).tolist():
            if j <= i or not (usable[i] and usable[j]):
                continue
            common = sorted(known[i] & known[j])
            if len(common) < 3:
                continue
            triples = np.asarray(list(itertools.combinations(common, 3)))
            if robust_triangle[triples[:, 0], triples[:, 1], triples[:, 2]].any():
                links[i].append(j)
                links[j].append(i)
    order = np.full(n, -1, np.int64)
    parent = np.full(n, -1, np.int64)
    reached = np.zeros(n, bool)
    if usable.any():
        root = int(np.argmax(np.where(usable, localized.sum(1), -1)))
        queue, count = collections.deque([root]), 0
        reached[root] = True
        while queue:
            i = queue.popleft()
            order[count], count = i, count + 1
            for j in links[i]:
                if not reached[j]:
                    reached[j], parent[j] = True, i
                    queue.append(j)
    pairs = []
    for j in range(n):
        if parent[j] < 0:
            pairs.append([])
            continue
        slot_j = {int(v): s for s, v in enumerate(members[j]) if v >= 0}
        slot_p = {int(v): s for s, v in enumerate(members[parent[j]]) if v >= 0}
        pairs.append([(slot_j[v], slot_p[v]) for v in sorted(known[j] & known[parent[j]])])
    size = max([len(p) for p in pairs] + [3])
    shared = np.zeros((n, size, 2), np.int64)
    shared_valid = np.zeros((n, size), bool)
    for j, p in enumerate(pairs):
        if p:
            shared[j, : len(p)] = p
            shared_valid[j, : len(p)] = True
    return NetworkPlan(
        members=members,
        distances=local_d.astype(np.float32),
        measured=local_m,
        seed=seed,
        steps=steps,
        step_valid=step_valid,
        localized=localized,
        order=order,
        parent=parent,
        shared=shared,
        shared_valid=shared_valid,
        node_localized=reached & usable,
    )


def stack_plans(plans: list[NetworkPlan]) -> NetworkPlan:
    """Plans of several networks padded to one size and stacked on a leading axis, for
    ``jax.vmap(localize_network)`` (padding: unmeasured slots, invalid steps and shared
    pairs, and unreached clusters and nodes)."""
    if not plans:
        raise ValueError("stack_plans needs at least one plan")
    n = max(p.members.shape[0] for p in plans)
    c = max(p.members.shape[1] for p in plans)
    s = max(p.steps.shape[1] for p in plans)
    k = max(p.shared.shape[1] for p in plans)
    fills = dict(members=-1, order=-1, parent=-1)

    def pad(name, value, shape):
        widths = [(0, size - now) for size, now in zip(shape, value.shape, strict=False)]
        widths += [(0, 0)] * (value.ndim - len(shape))
        return np.pad(value, widths, constant_values=fills.get(name, 0))

    shapes = dict(
        members=(n, c),
        distances=(n, c, c),
        measured=(n, c, c),
        seed=(n,),
        steps=(n, s),
        step_valid=(n, s),
        localized=(n, c),
        order=(n,),
        parent=(n,),
        shared=(n, k),
        shared_valid=(n, k),
        node_localized=(n,),
    )
    fields = {
        name: np.stack([pad(name, getattr(p, name), shape) for p in plans])
        for name, shape in shapes.items()
    }
    return NetworkPlan(**fields)


# ------------------------------------------------------------------ numbers (JAX)


def refine_positions(
    positions: Float[Array, "C 2"],
    distances: Float[Array, "C C"],
    measured: Bool[Array, "C C"],
    movable: Bool[Array, "C"],
    iterations: int = 10,
) -> Float[Array, "C 2"]:
    """Phase II: Levenberg-Marquardt on ``sum_{a < b} (||p_a - p_b|| - d_ab)^2`` over the
    ``measured`` pairs of ``movable`` nodes, which alone move (fixed ``iterations``; a
    step that raises the cost is not taken; the damping also fixes the free rotation
    and translation)."""
    iterations = static_int("iterations", iterations)
    p0 = jnp.asarray(positions)
    count = p0.shape[0]
    pair = jnp.asarray(measured) & movable[:, None] & movable[None, :]
    pair = pair & jnp.triu(jnp.ones((count, count), bool), 1)
    w = pair.astype(p0.dtype)
    eye = jnp.eye(2 * count, dtype=p0.dtype)
    free = jnp.repeat(movable, 2).astype(p0.dtype)

    def residuals(p):
        delta = p[:, None, :] - p[None, :, :]
        norm = jnp.sqrt(jnp.sum(delta**2, -1) + 1e-12)
        return w * (norm - distances)

    def cost(p):
        return jnp.sum(residuals(p) ** 2)

    def step(state, _):
        p, damping = state
        flat = lambda x: residuals(x.reshape(count, 2)).reshape(-1)  # noqa: E731
        r = flat(p.reshape(-1))
        jac = jax.jacfwd(flat)(p.reshape(-1)) * free[None, :]  # [C*C, 2C]
        normal = jac.T @ jac
        damped = normal + damping * (jnp.diag(jnp.diag(normal)) + 1e-9 * eye) + jnp.diag(1.0 - free)
        candidate = p - jnp.linalg.solve(damped, jac.T @ r).reshape(count, 2)
        better = jnp.all(jnp.isfinite(candidate)) & (cost(candidate) <= cost(p))
        p = jnp.where(better, candidate, p)
        damping = jnp.clip(jnp.where(better, damping / 3.0, damping * 3.0), 1e-9, 1e9)
        return (p, damping), None

    (p, _), _ = jax.lax.scan(step, (p0, jnp.asarray(1e-3, p0.dtype)), None, iterations)
    return p


def _cluster_coordinates(distances, seed, steps, step_valid, localized, iterations: int):
    """Phase I's numbers in one cluster: its slots' local coordinates ``[C, 2]``."""
    count = distances.shape[0]
    quad = distances[seed[:, None], seed[None, :]]
    positions = jnp.zeros((count, 2), distances.dtype).at[seed].set(quad_coordinates(quad))

    def step(positions, item):
        (new, a, b, c), valid = item
        anchors = positions[jnp.stack([a, b, c])]
        ranges = distances[new, jnp.stack([a, b, c])]
        mirror = two_range_fix(anchors[:2], ranges[:2]).solutions
        start = third_anchor_solution(mirror, anchors[2], ranges[2])
        fix = range_fix(anchors, ranges, start, iterations=iterations)
        return jnp.where(valid, positions.at[new].set(fix.position), positions), None

    positions, _ = jax.lax.scan(step, positions, (tuple(steps.T), step_valid))
    return jnp.where(localized[:, None], positions, 0.0)


def localize_network(
    plan: NetworkPlan, iterations: int = 10, refine_iterations: int = 0
) -> NetworkFix:
    """The positions of a :func:`plan_network` plan (Phases I to III, module doc).

    Args:
        plan: one network's plan (``jax.vmap`` over :func:`stack_plans`' for many).
        iterations: Gauss-Newton steps of each trilateration.
        refine_iterations: Phase II's Levenberg-Marquardt steps per cluster (0: no
            Phase II).

    Returns:
        A :class:`NetworkFix`, in the root cluster's frame (fixed up to a rigid motion
        and a reflection: compare with the truth through :func:`aligned_errors`).
    """
    iterations = static_int("iterations", iterations)
    refine_iterations = static_int("refine_iterations", refine_iterations, minimum=0)
    distances = jnp.asarray(plan.distances, jnp.float32)
    localized = jnp.asarray(plan.localized)
    local = jax.vmap(_cluster_coordinates, in_axes=(0, 0, 0, 0, 0, None))(
        distances,
        jnp.asarray(plan.seed),
        jnp.asarray(plan.steps),
        jnp.asarray(plan.step_valid),
        localized,
        iterations,
    )
    if refine_iterations:
        local = jax.vmap(refine_positions, in_axes=(0, 0, 0, 0, None))(
            local, distances, jnp.asarray(plan.measured), localized, refine_iterations
        )
        local = jnp.where(localized[..., None], local, 0.0)

    # Phase III: each cluster into its parent's frame, composed in breadth-first order.
    parent = jnp.asarray(plan.parent)
    shared = jnp.asarray(plan.shared)
    safe_parent = jnp.maximum(parent, 0)
    source = jnp.take_along_axis(local, shared[..., 0:1], axis=1)  # [N, K, 2]
    target = jnp.take_along_axis(local[safe_parent], shared[..., 1:2], axis=1)
    weights = jnp.asarray(plan.shared_valid, local.dtype)
    moves = jax.vmap(register_points, in_axes=(0, 0, None, 0))(source, target, True, weights)
    count = local.shape[0]

    def compose(state, cluster):
        rotation, translation = state
        p = parent[jnp.maximum(cluster, 0)]
        has_parent = (cluster >= 0) & (p >= 0)
        c, q = jnp.maximum(cluster, 0), jnp.maximum(p, 0)
        new_r = rotation[q] @ moves.rotation[c]
        new_t = rotation[q] @ moves.translation[c] + translation[q]
        rotation = rotation.at[c].set(jnp.where(has_parent, new_r, rotation[c]))
        translation = translation.at[c].set(jnp.where(has_parent, new_t, translation[c]))
        return (rotation, translation), None

    start = (jnp.tile(jnp.eye(2, dtype=local.dtype), (count, 1, 1)), jnp.zeros((count, 2)))
    (rotation, translation), _ = jax.lax.scan(compose, start, jnp.asarray(plan.order))
    own = local[:, 0, :]  # each node's own cluster's estimate of it (slot 0)
    positions = jnp.einsum("nij,nj->ni", rotation, own) + translation
    node_localized = jnp.asarray(plan.node_localized)
    positions = jnp.where(node_localized[:, None], positions, 0.0)
    return NetworkFix(positions=positions, localized=node_localized, cluster_positions=local)


def aligned_positions(
    estimate: Float[Array, "N D"], truth: Float[Array, "N D"], mask: Bool[Array, "N"]
) -> Float[Array, "N D"]:
    """``R p_i + t``: the estimates moved by the least-squares rigid motion and reflection
    ``(R, t)`` that brings the ``mask``-ed ones onto the truth (an anchor-free network is
    fixed only up to one)."""
    move = register_points(estimate, truth, True, jnp.asarray(mask, jnp.float32))
    return jnp.asarray(estimate) @ move.rotation.T + move.translation[None]


def aligned_errors(
    estimate: Float[Array, "N D"], truth: Float[Array, "N D"], mask: Bool[Array, "N"]
) -> Float[Array, "N"]:
    """Position errors ``||R p_i + t - x_i||`` after :func:`aligned_positions`; 0 outside
    ``mask``."""
    moved = aligned_positions(estimate, truth, mask)
    errors = jnp.linalg.norm(moved - jnp.asarray(truth, moved.dtype), axis=-1)
    return jnp.where(jnp.asarray(mask), errors, 0.0)
