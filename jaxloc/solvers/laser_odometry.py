"""Laser odometry: the motion between consecutive laser scans of a log, by correlative scan
matching of each scan against a local grid of the scans before it (Olson, "Real-time
correlative scan matching", ICRA 2009; :mod:`jaxloc.solvers.scan_matching`).

For scans ``z_0 .. z_{S-1}`` the increment ``u_k`` (``k >= 1``) is the pose of scan ``k`` in
the frame of scan ``k - 1``, as :attr:`jaxloc.io.CarmenLog.odometry_increments`. Scan
``k`` is matched against the score grid of the last ``K`` scans (``num_previous``; ``K =
1`` is scan-to-scan) placed at their laser-odometry poses in the frame of scan ``k - 1``:

    P_{k-1, k-1} = 0,    P_{k-1, j} = u_{k-1}^-1 (+) P_{k-2, j}    (k - K <= j < k - 1),
    g_k = local_score_grid(z_{k-K..k-1}, P_{k-1, k-K..k-1}),
    u_k = argmax_{x in W(prior_k)} S_k(x),    S_k(x) = (1 / V) sum_b g_k(x (+) p_{k, b}),

``p_{k, b}`` the end points of the valid beams of scan ``k`` in its own frame. The window
``W`` is centred on the wheel-odometry increment where the log has one (``window``), and
on zero motion where it is missing (``wide_window``, a wider search for a robot that may
have moved anywhere nearby); ``search="both"`` searches the wide window as well for every
scan and keeps the better match. The covariance ``Sigma_k`` is the score surface's (Olson
2009; :class:`~jaxloc.solvers.ScanMatch`). A featureless scan (too few valid beams, fewer
than ``min_valid_fraction`` of ``B`` in it or in scan ``k - 1``, or no distinct peak) sets
``no_match``: its increment is the prior, and its covariance that of a pose uniform over
the window, ``diag((2 w_x)^2, (2 w_y)^2, (2 w_theta)^2) / 12``. The
scan still joins the local grid, at the prior.

The whole log is one ``lax.scan`` over the scans (the local grid is carried from step to
step), so :meth:`LaserOdometry.match_log` runs under ``jit`` and ``vmap`` (over logs of
one shape) and traces once per log shape. Row 0 of every output is the first scan's: zero
increment, zero covariance, ``no_match`` False.

Example (a room, a robot driving through it; the odometry is 5 cm and 2 deg off per step):
    >>> from jaxloc import io, maps, sim
    >>> data = np.zeros((80, 120), np.int8)
    >>> data[[0, -1], :] = data[:, [0, -1]] = data[30:45, 50:56] = data[60:, 90:92] = 100
    >>> grid = maps.OccupancyGrid.create(data, resolution=0.05)
    >>> steps = jnp.array([[0.0, 0.0, 0.0]] + [[0.3, 0.05, 0.08]] * 5)
    >>> truth = jnp.asarray(io.chain_increments(np.array([1.0, 1.0, 0.2]), steps))
    >>> beam_angles = sim.laser_beam_angles(181)
    >>> ranges = maps.raycast(grid, truth, beam_angles, 8.0)                # [6, 181]
    >>> odometry = LaserOdometry.create(window=(0.2, 0.2, 0.1), reach=8.0)
    >>> wheel = steps + jnp.array([[0.05, -0.05, 0.035]])
    >>> found = jax.jit(odometry.match_log)(ranges, beam_angles, wheel)
    >>> found.increments.shape, found.covariances.shape, bool(found.no_match.any())
    ((6, 3), (6, 3, 3), False)
    >>> errors = relative_pose_errors(found.increments, truth)            # [5, 2]
    >>> bool(errors[:, 0].max() < 0.06), bool(errors[:, 1].max() < 0.02)
    (True, True)
"""

from __future__ import annotations

import math
from typing import NamedTuple

import jax.numpy as jnp
from flax import struct
from jax import lax
from jaxtyping import Array, Bool, Float, Int

from jaxloc import geometry
from jaxloc._validation import check_shape, static_int, static_number
from jaxloc.sensors.laser import valid_beams
from jaxloc.sensors.likelihood_field import LikelihoodFieldModel
from jaxloc.solvers.scan_matching import (
    CorrelativeScanMatcher,
    local_score_grid,
    score_pyramid,
)

__all__ = [
    "LASER_SEARCHES",
    "LaserIncrements",
    "LaserOdometry",
    "better_matches",
    "relative_pose_errors",
]

# Where :meth:`LaserOdometry.match_log` searches: around the wheel increment only, or also
# over the wide window around zero motion, keeping the better-scoring match.
LASER_SEARCHES = ("wheel", "both")

_WINDOW = (0.5, 0.5, math.radians(20.0))
_WIDE_WINDOW = (1.5, 1.5, math.radians(60.0))


class LaserIncrements(NamedTuple):
    """Laser odometry of a log of ``S`` scans (row 0: the first scan, no increment).

    Fields:
        increments: ``[S, 3]`` pose ``(dx, dy, dtheta)`` of scan ``k`` in the frame of scan
            ``k - 1``; the prior where ``no_match``.
        covariances: ``[S, 3, 3]`` of each increment (module doc).
        no_match: ``[S]`` bool, too few valid beams (in the scan or in scan ``k - 1``) or
            no distinct peak.
        scores: ``[S]`` mean log-score per valid beam of the best candidate.
        num_valid: ``[S]`` int32, beams scored.
        optimal: ``[S]`` bool, the best candidate is provably the window's best
            (:attr:`~jaxloc.solvers.ScanMatch.optimal`; always for the exhaustive search).
        wide: ``[S]`` bool, the match is the wide window's around zero motion (no
            odometry there, or ``search="both"`` kept it).
    """

    increments: Float[Array, "S 3"]
    covariances: Float[Array, "S 3 3"]
    no_match: Bool[Array, "S"]
    scores: Float[Array, "S"]
    num_valid: Int[Array, "S"]
    optimal: Bool[Array, "S"]
    wide: Bool[Array, "S"]

    def widened(self, wide_floor_std) -> LaserIncrements:
        """These increments with ``diag(wide_floor_std^2)`` (``(x m, y m, theta rad)``)
        added to the covariance of every match from the wide window: there the search had
        no wheel prior, and a match between look-alike places is more likely."""
        floor = jnp.asarray(wide_floor_std, self.covariances.dtype)
        check_shape("wide_floor_std", floor, "3", dtype="real")
        added = jnp.where(self.wide[:, None, None], jnp.diag(floor * floor), 0.0)
        return self._replace(covariances=self.covariances + added)


def better_matches(
    first: LaserIncrements, second: LaserIncrements, margin: float = 0.0
) -> LaserIncrements:
    """Per scan, the match of ``second`` where it matched and ``first`` did not, or both
    matched and ``second`` scores more than ``margin`` higher; else ``first``'s (all
    fields together)."""
    better = ~second.no_match & (first.no_match | (second.scores > first.scores + margin))

    def pick(a, b):
        return jnp.where(better.reshape(better.shape + (1,) * (a.ndim - 1)), b, a)

    return LaserIncrements(*(pick(a, b) for a, b in zip(first, second, strict=True)))


def _uniform_covariance(window, dtype) -> Float[Array, "3 3"]:
    return jnp.diag(jnp.square(2.0 * jnp.asarray(window, dtype)) / 12.0)


@struct.dataclass
class LaserOdometry:
    """Scan-to-scan or scan-to-local-map laser odometry over a log (module doc); build with
    :meth:`create`. ``model`` scores an end point by its distance to the nearest end point of
    the earlier scans (its ``sigma`` is a leaf); every other field is static.

    Fields:
        model: the :class:`~jaxloc.sensors.LikelihoodFieldModel` of the local grids.
        matcher: the search around the wheel-odometry prior (``window``).
        wide_matcher: the search around zero motion where odometry is missing.
        resolution: cell size of the local grid (metres).
        num_previous: ``K``, scans in the local grid (1: scan-to-scan).
        grid_shape: ``(H, W)`` cells of the local grid, centred on scan ``k - 1``.
        max_distance: distance (metres) at which the grid's score stops falling.
        multi_resolution: search with :meth:`~jaxloc.solvers.CorrelativeScanMatcher.
            match_multi_resolution` (else exhaustively).
        factor, wide_factor: the pyramids' block sizes of the two searches.
        min_valid_fraction: a scan with fewer valid beams than this fraction of its ``B``,
            or matched against a scan with fewer, gives ``no_match`` (a scan that lost most
            of its beams, to no return or occlusion, matches only what is left, often
            wrongly).
        wide_margin: how much higher the wide window's score must be, ``search="both"``.
    """

    model: LikelihoodFieldModel
    matcher: CorrelativeScanMatcher = struct.field(pytree_node=False)
    wide_matcher: CorrelativeScanMatcher = struct.field(pytree_node=False)
    resolution: float = struct.field(pytree_node=False, default=0.05)
    num_previous: int = struct.field(pytree_node=False, default=1)
    grid_shape: tuple = struct.field(pytree_node=False, default=(320, 320))
    max_distance: float = struct.field(pytree_node=False, default=0.5)
    multi_resolution: bool = struct.field(pytree_node=False, default=True)
    factor: int = struct.field(pytree_node=False, default=4)
    wide_factor: int = struct.field(pytree_node=False, default=8)
    min_valid_fraction: float = struct.field(pytree_node=False, default=0.0)
    wide_margin: float = struct.field(pytree_node=False, default=0.0)

    @classmethod
    def create(
        cls,
        window=_WINDOW,
        wide_window=_WIDE_WINDOW,
        *,
        resolution: float = 0.05,
        angular_step: float = math.radians(1.0),
        sigma: float = 0.05,
        reach: float = 8.0,
        min_range: float = 0.0,
        num_previous: int = 1,
        max_distance: float = 0.5,
        multi_resolution: bool = True,
        factor: int = 4,
        wide_factor: int = 8,
        top_k: int = 16,
        min_points: int = 10,
        min_contrast: float = 0.05,
        temperature: float = 1.0,
        refine_steps: int = 0,
        min_valid_fraction: float = 0.0,
        wide_margin: float = 0.0,
    ) -> LaserOdometry:
        """Build from readable values.

        Args:
            window: half-widths ``(x, y, theta)`` (metres, metres, radians) of the search
                around the wheel-odometry increment.
            wide_window: the same around zero motion, where odometry is missing.
            resolution: cell size of the local grid (metres), the translation step.
            angular_step: heading step (radians).
            sigma: ``sigma`` of the local grid's likelihood field (metres).
            reach: beams at or beyond this range are neither mapped nor matched; the local
                grid spans ``reach`` plus the wide window's translation around scan
                ``k - 1``.
            min_range: beams at or below this range are not used.
            num_previous: ``K`` scans in the local grid (1: scan-to-scan).
            max_distance: distance cap of the grid's distance field (metres).
            multi_resolution, factor, wide_factor, top_k: the multi-resolution search
                (:func:`~jaxloc.solvers.score_pyramid`, ``top_k`` coarse candidates).
            min_points, min_contrast, temperature, refine_steps: as
                :meth:`~jaxloc.solvers.CorrelativeScanMatcher.create`.
            min_valid_fraction: in ``[0, 1]``; a scan with fewer valid beams than this
                fraction of its beams gives ``no_match``, and so does the scan after it.
            wide_margin: ``search="both"`` keeps the wide window's match only where its
                score beats the wheel window's by more than this (log units per beam, at
                least 0): in a place that repeats, a wrong match elsewhere in the wide
                window can score a little higher than the right one.
        """
        resolution = static_number("resolution", resolution, low=0.0, low_open=True)
        reach = static_number("reach", reach, low=0.0, low_open=True)
        sigma = static_number("sigma", sigma, low=0.0, low_open=True)
        if not isinstance(multi_resolution, bool):
            raise ValueError(f"multi_resolution must be true or false, got {multi_resolution!r}")
        options = dict(
            angular_step=angular_step,
            min_range=min_range,
            max_range=reach,
            min_points=min_points,
            min_contrast=min_contrast,
            temperature=temperature,
            top_k=top_k,
            refine_steps=refine_steps,
        )
        matcher = CorrelativeScanMatcher.create(window=window, **options)
        try:
            wide_matcher = CorrelativeScanMatcher.create(window=wide_window, **options)
        except ValueError as error:
            raise ValueError(f"wide_{error}") from None
        half = reach + max(wide_matcher.window[:2]) + 2 * resolution
        size = 2 * math.ceil(half / resolution)
        return cls(
            model=LikelihoodFieldModel.create(
                z_hit=0.95, z_rand=0.05, sigma=sigma, max_range=reach
            ),
            matcher=matcher,
            wide_matcher=wide_matcher,
            resolution=resolution,
            num_previous=static_int("num_previous", num_previous),
            grid_shape=(size, size),
            max_distance=static_number("max_distance", max_distance, low=0.0, low_open=True),
            multi_resolution=multi_resolution,
            factor=static_int("factor", factor),
            wide_factor=static_int("wide_factor", wide_factor),
            min_valid_fraction=static_number(
                "min_valid_fraction", min_valid_fraction, low=0.0, high=1.0
            ),
            wide_margin=static_number("wide_margin", wide_margin, low=0.0),
        )

    def match_log(
        self,
        ranges: Float[Array, "S B"],
        beam_angles: Float[Array, "B"],
        odometry_increments: Float[Array, "S 3"] | None = None,
        odometry_missing: Bool[Array, "S"] | None = None,
        search: str = "wheel",
    ) -> LaserIncrements:
        """Laser odometry of a whole log (module doc).

        Args:
            ranges: ``[S, B]`` metres (no return as ``inf``, NaN not scored).
            beam_angles: ``[B]`` radians in the sensor frame.
            odometry_increments: ``[S, 3]`` wheel-odometry increments (row 0 unused); the
                prior of each match. ``None``: missing everywhere.
            odometry_missing: ``[S]`` bool, increments that are missing (searched over the
                wide window around zero motion instead). ``None``: none missing, unless
                ``odometry_increments`` is ``None``; a non-finite increment also counts
                as missing.
            search: ``"wheel"``, the window around each wheel increment (the wide window
                where it is missing); ``"both"``, every scan also over the wide window
                around zero motion on the same local grid, keeping the better match by the
                rule of :func:`better_matches` with ``wide_margin`` (a reversed or slipping
                wheel increment can hold the first search away from the true motion). With
                ``num_previous=1`` this is :func:`better_matches` of the two searches run
                separately.

        Returns:
            :class:`LaserIncrements` of ``S`` rows.
        """
        if search not in LASER_SEARCHES:
            raise ValueError(f"search must be one of {', '.join(LASER_SEARCHES)}, got {search!r}")
        return self._match_log(
            ranges, beam_angles, odometry_increments, odometry_missing, search == "both"
        )

    def _match_log(self, ranges, beam_angles, odometry_increments, odometry_missing, both):
        sizes = {}
        check_shape("ranges", ranges, "S B", dtype="real", sizes=sizes)
        check_shape("beam_angles", beam_angles, "B", dtype="real", sizes=sizes)
        ranges = jnp.asarray(ranges)
        dtype = ranges.dtype if jnp.issubdtype(ranges.dtype, jnp.floating) else jnp.float32
        ranges, beam_angles = ranges.astype(dtype), jnp.asarray(beam_angles).astype(dtype)
        num_scans = ranges.shape[0]
        if odometry_increments is None:
            odometry_increments = jnp.zeros((num_scans, 3), dtype)
            odometry_missing = jnp.ones(num_scans, bool)
        check_shape("odometry_increments", odometry_increments, "S 3", dtype="real", sizes=sizes)
        increments = jnp.asarray(odometry_increments).astype(dtype)
        if odometry_missing is None:
            odometry_missing = jnp.zeros(num_scans, bool)
        check_shape("odometry_missing", odometry_missing, "S", dtype="bool", sizes=sizes)
        missing = jnp.asarray(odometry_missing, bool) | ~jnp.all(jnp.isfinite(increments), -1)
        priors = jnp.where(missing[:, None], 0.0, increments)

        num_previous = self.num_previous
        min_valid = math.ceil(self.min_valid_fraction * ranges.shape[1])
        empty = jnp.full((num_previous, 3), jnp.nan, dtype)
        history = (
            jnp.zeros((num_previous, ranges.shape[1]), dtype).at[-1].set(ranges[0]),
            empty.at[-1].set(0.0),  # poses in the frame of the newest scan; NaN: no scan
        )

        def step(history, scan):
            past_ranges, past_poses = history
            scan_ranges, prior, wide = scan
            # The newest earlier scan builds most of the grid: too few of its beams valid
            # and there is little to match against either.
            newest = valid_beams(
                past_ranges[-1], self.matcher.min_range, self.matcher.max_range, False
            )
            thin_grid = jnp.sum(newest & jnp.isfinite(beam_angles)) < min_valid
            grid = local_score_grid(
                past_ranges,
                beam_angles,
                past_poses,
                self.model,
                self.grid_shape,
                self.resolution,
                min_range=self.matcher.min_range,
                max_range=self.matcher.max_range,
                max_distance=self.max_distance,
            )

            def search(matcher, factor, prior):
                def run(_):
                    if self.multi_resolution:
                        pyramid = score_pyramid(grid, factor)
                        match = matcher.match_multi_resolution(
                            pyramid, scan_ranges, beam_angles, prior
                        )
                    else:
                        match = matcher.match(grid, scan_ranges, beam_angles, prior)
                    # Too few valid beams for this scan's width: no match, the prior.
                    no_match = match.no_match | (match.num_valid < min_valid) | thin_grid
                    covariance = jnp.where(
                        no_match, _uniform_covariance(matcher.window, dtype), match.covariance
                    )
                    return (
                        jnp.where(no_match, prior, match.pose),
                        covariance,
                        no_match,
                        match.score,
                        match.num_valid,
                        match.optimal,
                        jnp.asarray(matcher is self.wide_matcher),
                    )

                return run

            found = lax.cond(
                wide,
                search(self.wide_matcher, self.wide_factor, prior),
                search(self.matcher, self.factor, prior),
                None,
            )
            if both:
                # The wide window around zero motion too, on the same grid (its score is
                # comparable); the better match is kept and joins the history.
                zero = search(self.wide_matcher, self.wide_factor, jnp.zeros_like(prior))(None)
                better = ~zero[2] & (found[2] | (zero[3] > found[3] + self.wide_margin))
                found = tuple(jnp.where(better, b, a) for a, b in zip(found, zero, strict=True))
            increment = found[0]
            moved = geometry.relative_pose(increment[None, :], past_poses)
            history = (
                jnp.concatenate([past_ranges[1:], scan_ranges[None]], 0),
                jnp.concatenate([moved[1:], jnp.zeros((1, 3), dtype)], 0),
            )
            return history, found

        _, found = lax.scan(step, history, (ranges[1:], priors[1:], missing[1:]))
        increment, covariance, no_match, score, num_valid, optimal, searched_wide = found
        first = lambda x, value: jnp.concatenate([jnp.full((1,) + x.shape[1:], value, x.dtype), x])
        return LaserIncrements(
            increments=first(increment, 0),
            covariances=first(covariance, 0),
            no_match=first(no_match, False),
            scores=first(score, 0),
            num_valid=first(num_valid, 0),
            optimal=first(optimal, True),
            wide=first(searched_wide, False),
        )


def relative_pose_errors(
    increments: Float[Array, "S 3"], poses: Float[Array, "S 3"]
) -> Float[Array, "S-1 2"]:
    """Relative pose error between consecutive scans: translation (metres) and absolute
    rotation (radians) of ``e_k = (poses_{k-1}^-1 (+) poses_k)^-1 (+) increments_k`` for
    ``k = 1 .. S - 1``, ``[S - 1, 2]``."""
    check_shape("increments", increments, "S 3")
    check_shape("poses", poses, "S 3")
    truth = geometry.relative_pose(poses[:-1], poses[1:])
    error = geometry.relative_pose(truth, jnp.asarray(increments)[1:])
    return jnp.stack([jnp.hypot(error[:, 0], error[:, 1]), jnp.abs(error[:, 2])], -1)
