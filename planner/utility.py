"""Viewpoint utility: the paper's weighted sum of five normalised scores, eq. (1)-(2).

``U = sum_i w_i u_i`` with ``sum_i w_i = 1`` and every ``u_i`` in [0, 1], so
``U`` is in [0, 1]. The five scores of a viewpoint, and how each is normalised:

1. ``frontier``: frontier voxels seen by the simulated sensor, divided by the largest
   count among all candidates of the cycle (all three sets together, so utilities
   compare across sets); 0 when no candidate sees any.
2. ``occupied``: occupied voxels seen, normalised the same way.
3. ``distance_current``: travel distance ``d`` from the vehicle,
   ``exp(-d / travel_scale)``: 1 at the vehicle, 0.37 at one ``travel_scale``.
4. ``distance_visited``: distance ``d_v`` to the closest previously visited position,
   ``1 - exp(-d_v / novelty_scale)``: 0 on a visited spot, towards 1 far from all.
5. ``sensing_range``: how close the nearest occupied voxel in view, ``r``, is to the
   optimal sensing range ``r*``, the difference normalised over the sensor's range
   ``[0, D]`` (``D`` the sensing distance): ``r / r*`` below ``r*``,
   ``(D - r) / (D - r*)`` above it, so 1 at ``r*`` and 0 at contact and at the range's
   end; 0 when nothing is in view.

Beyond the paper, a viewpoint's ``feasibility`` in [0, 1] (from the water current and
the vehicle's thrust margin, see :func:`current_feasibility`) multiplies the sum:
viewpoints the vehicle cannot hold get 0, those near its thrust limits are discounted.
"""

from __future__ import annotations

from dataclasses import dataclass, fields

import numpy as np
from numpy.typing import ArrayLike

from merrow import checks
from merrow.control.allocation import ThrusterAllocator
from merrow.control.vehicle_model import VehicleModel
from merrow.frames import FloatArray

SCORE_NAMES = ("frontier", "occupied", "distance_current", "distance_visited", "sensing_range")


@dataclass(frozen=True)
class UtilityWeights:
    """Weights of the five scores; normalised to sum 1 by :meth:`normalised`.

    Attributes:
        frontier: Weight of the frontier voxels seen.
        occupied: Weight of the occupied voxels seen.
        distance_current: Weight of closeness to the vehicle.
        distance_visited: Weight of distance from previously visited positions.
        sensing_range: Weight of viewing at the optimal sensing range.
    """

    frontier: float = 0.4
    occupied: float = 0.1
    distance_current: float = 0.2
    distance_visited: float = 0.15
    sensing_range: float = 0.15

    def __post_init__(self) -> None:
        checks.finite(self)
        checks.non_negative(self, *SCORE_NAMES)
        checks.require(
            self.as_array().sum() > 0,
            "frontier",
            f"expected weights with a positive sum, got {dict(zip(SCORE_NAMES, self.as_array(), strict=True))}",
        )

    def as_array(self) -> FloatArray:
        """The weights in :data:`SCORE_NAMES` order, as given."""
        return np.array([getattr(self, f.name) for f in fields(self)], dtype=float)

    def normalised(self) -> FloatArray:
        """The weights scaled to sum 1 (eq. 2)."""
        values = self.as_array()
        return values / values.sum()


@dataclass(frozen=True)
class UtilitySettings:
    """How raw viewpoint figures become scores.

    Attributes:
        weights: The five weights.
        optimal_range: Best distance to the structure for the camera (m), below
            ``sensing_range``.
        sensing_range: The sensing distance ``D`` (m): the farthest the sensor sees,
            where the range score has fallen to 0. Missions fill it with the one sensing
            distance, the depth camera's range; 10 m is the default camera's.
        travel_scale: Distance at which closeness to the vehicle has fallen to 1/e (m).
        novelty_scale: Distance from visited positions at which novelty reaches 1 - 1/e (m).
    """

    weights: UtilityWeights = UtilityWeights()
    optimal_range: float = 3.0
    sensing_range: float = 10.0
    travel_scale: float = 15.0
    novelty_scale: float = 3.0

    def __post_init__(self) -> None:
        checks.finite(self)
        checks.positive(self, "optimal_range", "sensing_range", "travel_scale", "novelty_scale")
        checks.require(
            self.optimal_range < self.sensing_range,
            "optimal_range",
            f"expected a range below sensing_range ({self.sensing_range} m), got {self.optimal_range} m",
        )


@dataclass(frozen=True)
class UtilityBreakdown:
    """Scores of a batch of viewpoints.

    Attributes:
        scores: (N, 5) normalised scores ``u_i`` in :data:`SCORE_NAMES` order.
        weights: (5,) normalised weights ``w_i``.
        feasibility: (N,) current feasibility factor in [0, 1].
        utility: (N,) ``feasibility * sum_i w_i u_i``, in [0, 1].
    """

    scores: FloatArray
    weights: FloatArray
    feasibility: FloatArray
    utility: FloatArray

    def row(self, index: int) -> dict[str, float]:
        """One viewpoint's breakdown as a mapping (for logs and the console)."""
        out = {name: float(self.scores[index, k]) for k, name in enumerate(SCORE_NAMES)}
        out["feasibility"] = float(self.feasibility[index])
        out["utility"] = float(self.utility[index])
        return out


def _relative(counts: FloatArray) -> FloatArray:
    top = counts.max(initial=0.0)
    return counts / top if top > 0 else np.zeros_like(counts)


def score_viewpoints(
    settings: UtilitySettings,
    positions: ArrayLike,
    frontier_seen: ArrayLike,
    occupied_seen: ArrayLike,
    closest_occupied: ArrayLike,
    vehicle_position: ArrayLike,
    visited_positions: ArrayLike,
    feasibility: ArrayLike | None = None,
) -> UtilityBreakdown:
    """Utility of each viewpoint (eq. 1-2 of the paper, normalisation as in the module doc).

    Args:
        settings: Weights and scales.
        positions: (N, 3) viewpoint positions, NED (m).
        frontier_seen: (N,) frontier voxels seen by the simulated sensor.
        occupied_seen: (N,) occupied voxels seen.
        closest_occupied: (N,) distance to the nearest occupied voxel in view (m); nan or
            inf when none is in view.
        vehicle_position: (3,) current vehicle position (m).
        visited_positions: (M, 3) previously visited positions (m); may be empty.
        feasibility: (N,) factor in [0, 1]; all ones when None.

    Returns:
        The per-viewpoint scores, weights, feasibility and utility.
    """
    positions = np.asarray(positions, dtype=float).reshape(-1, 3)
    n = len(positions)
    frontier = np.asarray(frontier_seen, dtype=float).reshape(n)
    occupied = np.asarray(occupied_seen, dtype=float).reshape(n)
    closest = np.asarray(closest_occupied, dtype=float).reshape(n)
    travel = np.linalg.norm(positions - np.asarray(vehicle_position, dtype=float).reshape(1, 3), axis=1)
    visited = np.asarray(visited_positions, dtype=float).reshape(-1, 3)
    if len(visited):
        novelty_distance = np.min(np.linalg.norm(positions[:, None, :] - visited[None, :, :], axis=2), axis=1)
        novelty = 1.0 - np.exp(-novelty_distance / settings.novelty_scale)
    else:
        novelty = np.ones(n)
    in_view = np.isfinite(closest)
    range_score = np.zeros(n)
    r, best, reach = closest[in_view], settings.optimal_range, settings.sensing_range
    range_score[in_view] = np.clip(np.where(r <= best, r / best, (reach - r) / (reach - best)), 0.0, 1.0)
    scores = np.column_stack(
        [_relative(frontier), _relative(occupied), np.exp(-travel / settings.travel_scale), novelty, range_score]
    )
    weights = settings.weights.normalised()
    factor = np.ones(n) if feasibility is None else np.clip(np.asarray(feasibility, dtype=float).reshape(n), 0.0, 1.0)
    return UtilityBreakdown(scores=scores, weights=weights, feasibility=factor, utility=factor * (scores @ weights))


def current_feasibility(
    model: VehicleModel, yaws: ArrayLike, currents_ned: ArrayLike, required_margin: float = 0.2
) -> FloatArray:
    """How well the vehicle can hold station at each heading in the given current.

    The hydrodynamic load of holding still (``nu = 0``, so ``nu_r = -R^T v_c``) plus the
    restoring wrench is allocated to the thrusters; the margin is
    ``1 - max_i |f_i| / f_limit_i``. The factor is 0 when the wrench cannot be produced
    (any thruster saturates), rises linearly with the margin and is 1 from
    ``required_margin`` on.

    Args:
        model: The vehicle.
        yaws: (N,) headings (rad), level attitude.
        currents_ned: (N, 3) or (3,) water velocity at each viewpoint, NED (m/s).
        required_margin: Thrust margin regarded as fully comfortable, in (0, 1].

    Returns:
        (N,) factors in [0, 1].
    """
    if not 0 < required_margin <= 1:
        raise ValueError(f"required_margin: expected a fraction in (0, 1], got {required_margin}")
    yaws = np.asarray(yaws, dtype=float).reshape(-1)
    currents = np.broadcast_to(np.asarray(currents_ned, dtype=float), (len(yaws), 3))
    allocator = ThrusterAllocator(model.thruster_matrix, model.thrust_min, model.thrust_max)
    out = np.empty(len(yaws))
    for i, (yaw, current) in enumerate(zip(yaws, currents, strict=True)):
        eta = np.array([0.0, 0.0, 0.0, 0.0, 0.0, yaw])
        # The wrench that keeps the vehicle still is the negative of the acceleration-
        # producing load at nu = 0: tau = M * 0 - (forces on a still vehicle).
        load = model.mass_matrix @ model.acceleration(eta, np.zeros(6), np.zeros(6), current)
        result = allocator.allocate(-load)
        if result.any_saturated:
            out[i] = 0.0
            continue
        limits = np.where(result.thrust >= 0, model.thrust_max, -model.thrust_min)
        margin = 1.0 - float(np.max(np.abs(result.thrust) / limits))
        out[i] = min(1.0, max(0.0, margin / required_margin))
    return out


class HeadingFeasibility:
    """:func:`current_feasibility` over a table of headings, kept while the current barely changes.

    The table is rebuilt when the current moves by more than 2 cm/s (the current changes
    over minutes); a heading is looked up at its nearest table entry.

    Args:
        model: The vehicle.
        required_margin: Thrust margin regarded as fully comfortable, in (0, 1].
        headings: Table entries over the full turn.
    """

    def __init__(self, model: VehicleModel, required_margin: float, headings: int = 36) -> None:
        self.model = model
        self.required_margin = required_margin
        self.headings = headings
        self._table: tuple[FloatArray, FloatArray] | None = None

    def __call__(self, yaws: FloatArray, current_ned: ArrayLike) -> FloatArray:
        """Feasibility factor in [0, 1] of each heading (rad) in the current (NED, m/s)."""
        n = self.headings
        current = np.asarray(current_ned, dtype=float)
        if self._table is None or np.linalg.norm(self._table[0] - current) > 0.02:
            grid = np.linspace(-np.pi, np.pi, n, endpoint=False)
            self._table = (current.copy(), current_feasibility(self.model, grid, current, self.required_margin))
        index = np.round((np.mod(yaws + np.pi, 2 * np.pi)) / (2 * np.pi) * n).astype(int) % n
        return self._table[1][index]
