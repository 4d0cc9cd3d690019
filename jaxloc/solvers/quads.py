"""The numeric kernels of robust-quadrilateral network localization (Moore, Leonard, Rus
and Teller, SenSys 2004): the robust-triangle test, robust quads, a quad's local
coordinates, and the registration of two clusters' coordinates.

**Robust triangles.** Noisy ranges can *flip* a node across the line through two others
(the mirror solution of trilateration). A triangle with shortest side ``b`` and smallest
angle ``theta`` is robust when

    b sin^2(theta) > d_min,        d_min = 3 sigma_d,

which bounds the probability of a flip by the measurement noise ``sigma_d`` (under 1 %
at ``3 sigma``). A quad (four nodes, all six distances) is robust when its four
sub-triangles are.

**A quad's coordinates** (the seed of the breadth-first localization): ``p0 = (0, 0)``,
``p1 = (d01, 0)``, ``p2 = (d02 cos a, d02 sin a)`` with
``cos a = (d01^2 + d02^2 - d12^2) / (2 d01 d02)``, and ``p3`` trilaterated from the
three by :func:`~jaxloc.solvers.range_fix` (Gauss-Newton: the linear circle-difference
solve compounds errors along a chain of quads), started from the mirror solution that
fits ``d23`` better.

**Registration** (Horn 1987; Umeyama 1991): the rotation ``R`` (a reflection allowed,
``det R = -1``, because a cluster's coordinates are fixed only up to one), and
translation ``t`` minimising ``sum_k ||R p_k + t - q_k||^2`` from the SVD of the centred
cross-covariance, ``R = V diag(1, ..., d) U^T``.

All functions are pure and fixed-size (``jit``, ``vmap`` over many networks); the graph
search over quads, whose shapes depend on the network, is left to the caller.

Example:
    >>> d = jnp.array([[0.0, 3.0, 4.0, 5.0], [3.0, 0.0, 5.0, 4.0],
    ...                [4.0, 5.0, 0.0, 3.0], [5.0, 4.0, 3.0, 0.0]])   # a 3 x 4 rectangle
    >>> bool(robust_quad(d, d_min=0.15))
    True
    >>> [[round(float(v), 3) for v in p] for p in quad_coordinates(d)]
    [[0.0, 0.0], [3.0, 0.0], [0.0, 4.0], [3.0, 4.0]]
"""

from __future__ import annotations

import itertools
from typing import NamedTuple

import jax.numpy as jnp
from jaxtyping import Array, Bool, Float

from jaxloc._validation import check_shape
from jaxloc.solvers.ranges import range_fix, two_range_fix

__all__ = [
    "Registration",
    "quad_coordinates",
    "register_points",
    "robust_quad",
    "robust_triangle",
    "triangle_robustness",
]

_TRIANGLES = tuple(itertools.combinations(range(4), 3))  # the four sub-triangles of a quad


class Registration(NamedTuple):
    """A rigid motion, a reflection allowed: ``q = rotation @ p + translation``.

    Fields:
        rotation: ``[D, D]`` orthogonal; ``det`` is ``-1`` when ``reflected``.
        translation: ``[D]``.
        reflected: ``[]`` bool.
        rms_error: ``[]`` root-mean-square ``||R p_k + t - q_k||`` over the points.
    """

    rotation: Float[Array, "D D"]
    translation: Float[Array, "D"]
    reflected: Bool[Array, ""]
    rms_error: Float[Array, ""]


def triangle_robustness(
    d_ab: Float[Array, "..."], d_bc: Float[Array, "..."], d_ca: Float[Array, "..."]
) -> Float[Array, "..."]:
    """``b sin^2(theta)`` of a triangle from its side lengths (``b`` the shortest side,
    ``theta`` the angle opposite it, the smallest: law of cosines); 0 for a degenerate
    triangle (sides that break the triangle inequality, or a zero side)."""
    sides = jnp.sort(jnp.stack(jnp.broadcast_arrays(d_ab, d_bc, d_ca), -1), axis=-1)
    b, c, a = sides[..., 0], sides[..., 1], sides[..., 2]
    ok = (b > 0) & (b + c > a) & jnp.all(jnp.isfinite(sides), axis=-1)
    cos = (c**2 + a**2 - b**2) / jnp.where(ok, 2.0 * c * a, 1.0)
    return jnp.where(ok, b * (1.0 - jnp.clip(cos, -1.0, 1.0) ** 2), 0.0)


def robust_triangle(d_ab, d_bc, d_ca, d_min: float) -> Bool[Array, "..."]:
    """Whether the triangle of side lengths ``d_ab, d_bc, d_ca`` is robust:
    ``b sin^2(theta) > d_min`` (module doc)."""
    return triangle_robustness(d_ab, d_bc, d_ca) > d_min


def _check_quad(distances):
    check_shape("distances", distances, "... 4 4", dtype="real", note="a quad's distances")
    return jnp.asarray(distances)


def robust_quad(distances: Float[Array, "... 4 4"], d_min: float) -> Bool[Array, "..."]:
    """Whether a quad is robust: its four sub-triangles are (module doc). ``distances``
    is the symmetric ``[4, 4]`` matrix of the six ranges (the diagonal is not read)."""
    d = _check_quad(distances)
    robust = [
        robust_triangle(d[..., i, j], d[..., j, k], d[..., k, i], d_min) for i, j, k in _TRIANGLES
    ]
    return jnp.all(jnp.stack(robust, -1), axis=-1)


def quad_coordinates(distances: Float[Array, "4 4"], iterations: int = 10) -> Float[Array, "4 2"]:
    """Local coordinates of a quad's nodes from its six ranges (module doc), ``[4, 2]``:
    node 0 at the origin, node 1 on +x, node 2 above the x axis. Meant for a quad that
    :func:`robust_quad` accepts; a degenerate one (a zero side) gives finite but
    meaningless coordinates."""
    d = _check_quad(distances)
    d01, d02, d12 = d[0, 1], d[0, 2], d[1, 2]
    product = jnp.where(d01 * d02 > 0, 2.0 * d01 * d02, 1.0)
    cos = jnp.clip((d01**2 + d02**2 - d12**2) / product, -1.0, 1.0)
    known = jnp.stack(
        [
            jnp.zeros(2, d.dtype),
            jnp.stack([d01, jnp.zeros((), d.dtype)]),
            d02 * jnp.stack([cos, jnp.sqrt(1.0 - cos**2)]),
        ]
    )
    # Start from the mirror solution of (d03, d13) that fits d23 better, then refine on all three.
    candidates = two_range_fix(known[:2], jnp.stack([d[0, 3], d[1, 3]])).solutions
    mismatch = jnp.abs(jnp.linalg.norm(candidates - known[2][None], axis=-1) - d[2, 3])
    start = candidates[jnp.argmin(mismatch)]
    fourth = range_fix(known, d[:3, 3], start, iterations=iterations).position
    return jnp.concatenate([known, fourth[None]])


def register_points(
    source: Float[Array, "K D"],
    target: Float[Array, "K D"],
    allow_reflection: bool = True,
    weights: Float[Array, "K"] | None = None,
) -> Registration:
    """The least-squares rigid motion (and reflection, when allowed) from ``source`` to
    ``target`` points, ``K >= D + 1`` pairs (module doc), each pair weighted by
    ``weights`` (default 1; a zero weight drops a padded pair). Pairs whose weights
    sum to zero give the identity."""
    sizes: dict = {}
    count, dim = check_shape("source", source, "K D", dtype="real", sizes=sizes)
    check_shape("target", target, "K D", dtype="real", sizes=sizes)
    if count < dim + 1:
        raise ValueError(f"source must hold at least {dim + 1} points in {dim}-D, got {count}")
    source, target = jnp.asarray(source), jnp.asarray(target)
    if weights is None:
        w = jnp.ones(count, source.dtype)
    else:
        check_shape("weights", weights, "K", dtype="real", sizes=sizes)
        w = jnp.asarray(weights, source.dtype)
    total = jnp.sum(w)
    share = w / jnp.where(total > 0, total, 1.0)
    mean_s, mean_t = share @ source, share @ target
    cross = (share[:, None] * (source - mean_s[None])).T @ (target - mean_t[None])  # [D, D]
    u, _, vt = jnp.linalg.svd(cross)
    proper = jnp.linalg.det(vt.T @ u.T)
    sign = jnp.ones(source.shape[1], source.dtype)
    if not allow_reflection:
        sign = sign.at[-1].set(jnp.sign(proper))
    rotation = jnp.where(total > 0, vt.T @ jnp.diag(sign) @ u.T, jnp.eye(dim, dtype=source.dtype))
    translation = jnp.where(total > 0, mean_t - rotation @ mean_s, 0.0)
    moved = source @ rotation.T + translation[None]
    rms = jnp.sqrt(share @ jnp.sum((moved - target) ** 2, axis=-1))
    return Registration(rotation, translation, jnp.linalg.det(rotation) < 0, rms)
