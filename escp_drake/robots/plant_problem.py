"""Problems for a plant's embedded system: joint-space goals, joint limits and the plant's own geometry.

- The goal in joint space is one row per degree of freedom on the embedding. For a circle,
  ``goal_rows="angle"`` (the default) is the wrapped angle to the goal,
  atan2(-sin(q_g) c + cos(q_g) s, cos(q_g) c + sin(q_g) s), zero at the goal angle only (a swing-up
  starts at the antipode, where the tangent row below is zero too); ``"tangent"`` is the linear row
  -sin(q_g) c + cos(q_g) s (model/pointwise.py's torus rows), which suits guesses that never
  approach the antipode. Then x = q_g for a prismatic joint, the quaternion's three rows
  (model/pointwise.py) and the position for a floating body; in torque mode also v = v_g.
- Joint position limits lo <= q <= hi are penalised rows on the embedding: on a circle
  cos(q - c) >= cos(L) with c = (lo + hi) / 2, L = (hi - lo) / 2, the linear row
  cos(L) - (cos c, sin c) . (x_c, x_s) <= 0 (exact on the circle when L < pi); for a prismatic
  joint the two rows q - hi <= 0 and lo - q <= 0.
- Obstacles and self-collision are the plant's collision geometries, with Drake's collision
  filters (adjacent bodies and the model's own groups) as SceneGraph applies them, as penalised
  signed distances (robots/collision.py) through q(x).
"""

from __future__ import annotations

from typing import Optional

import numpy as np

from ..model.penalty import LinearPenalty
from ..model.pointwise import PointwiseConstraint, quaternion_rows
from ..model.problem import Problem
from ..model.cost import Cost
from .collision import SignedDistancePenalty
from .plant_system import MODES, SECOND_ORDER, PlantModel, kinematic_system, resolve_bounds, torque_system


# rad, rad/s or m/s in the goal rows: the region a stabilising controller at the goal takes over from
TORQUE_GOAL_TOLERANCE = 0.05


def check_positions(model: PlantModel, label: str, q) -> np.ndarray:
    """q as the plant's positions: its shape, every entry finite, each joint within its limits, each
    floating base's quaternion of non-zero norm (Drake asserts, and stops the process, on a
    non-finite SetPositions; a start or goal outside the limits would cost a whole solve to refuse)."""
    emb = model.embedding
    try:
        q = np.asarray(q, dtype=float).reshape(-1)
    except (TypeError, ValueError):
        raise ValueError(f"{label} must be numbers, got {q!r}") from None
    if q.shape != (emb.num_positions,):
        raise ValueError(f"{label} has shape {q.shape}, expected ({emb.num_positions},) (the plant's positions)")
    bad = np.flatnonzero(~np.isfinite(q))
    if bad.size:
        raise ValueError(f"{label}[{int(bad[0])}] = {q[bad[0]]} is not finite ({label} = {q.tolist()})")
    lower, upper = model.plant.GetPositionLowerLimits(), model.plant.GetPositionUpperLimits()
    for b in emb.blocks:
        if b.kind not in ("revolute", "prismatic"):
            continue
        i = b.q_start
        if not lower[i] - 1e-9 <= q[i] <= upper[i] + 1e-9:
            raise ValueError(
                f"{label}[{i}] = {q[i]:.4g} is outside the limits [{lower[i]:.4g}, {upper[i]:.4g}] of joint {b.name!r}"
            )
    for b in emb.blocks:
        if b.kind == "quaternion_floating" and np.linalg.norm(q[b.q_start : b.q_start + 4]) < 1e-12:
            raise ValueError(
                f"{label}[{b.q_start}:{b.q_start + 4}], the quaternion of {b.name}, is zero: it has no orientation"
            )
    return q


def joint_goal_rows(model: PlantModel, q_goal: np.ndarray, state_dim: int) -> tuple[np.ndarray, np.ndarray]:
    """(C, d) with C x = d exactly at the positions q_goal, one row per degree of freedom."""
    emb = model.embedding
    q_goal = np.asarray(q_goal, dtype=float).reshape(-1)
    if q_goal.shape != (emb.num_positions,):
        raise ValueError(f"goal_q has shape {q_goal.shape}, expected ({emb.num_positions},) (the plant's positions)")
    rows, rhs = [], []
    for b in emb.blocks:
        s, i = b.x_start, b.q_start
        if b.kind in ("revolute", "planar"):
            if b.kind == "planar":
                for a in range(2):
                    r = np.zeros(state_dim)
                    r[s + a] = 1.0
                    rows.append(r)
                    rhs.append(q_goal[i + a])
                s, i = s + 2, i + 2
            r = np.zeros(state_dim)
            r[s], r[s + 1] = -np.sin(q_goal[i]), np.cos(q_goal[i])
            rows.append(r)
            rhs.append(0.0)
        elif b.kind == "prismatic":
            r = np.zeros(state_dim)
            r[s] = 1.0
            rows.append(r)
            rhs.append(q_goal[i])
        else:  # quaternion floating
            C, d = quaternion_rows(q_goal[i : i + 4], state_dim, s)
            rows.extend(C)
            rhs.extend(d)
            for a in range(3):
                r = np.zeros(state_dim)
                r[s + 4 + a] = 1.0
                rows.append(r)
                rhs.append(q_goal[i + 4 + a])
    return np.array(rows), np.array(rhs)


def joint_goal(
    model: PlantModel, q_goal: np.ndarray, state_dim: int, time: float, goal_v=None, goal_rows: str = "angle"
) -> PointwiseConstraint:
    """The goal constraint at ``time`` (the module's docstring); ``goal_v``: the velocities too (torque mode)."""
    if goal_rows not in ("angle", "tangent"):
        raise ValueError(f"goal_rows must be 'angle' or 'tangent', got {goal_rows!r}")
    C, d = joint_goal_rows(model, q_goal, state_dim)
    emb = model.embedding
    if goal_v is not None:
        nv = emb.num_velocities
        Cv = np.zeros((nv, state_dim))
        Cv[:, emb.position_dim :] = np.eye(nv)
        C, d = np.vstack([C, Cv]), np.concatenate([d, np.asarray(goal_v, dtype=float).reshape(nv)])
    if goal_rows == "tangent":
        return PointwiseConstraint(time, matrix=C, offset=d, name="goal")
    # the circles' rows become wrapped angles; the other rows stay linear
    circles = []  # (row, x index of cos, goal angle)
    row = 0
    q_goal = np.asarray(q_goal, dtype=float).reshape(-1)
    for b in emb.blocks:
        if b.kind == "revolute":
            circles.append((row, b.x_start, q_goal[b.q_start]))
            row += 1
        elif b.kind == "planar":
            circles.append((row + 2, b.x_start + 2, q_goal[b.q_start + 2]))
            row += 3
        else:
            row += {"prismatic": 1, "quaternion_floating": 6}[b.kind]

    def residual(x):
        g = C @ x - d
        out = np.array(list(g), dtype=object if g.dtype == object else float)
        for r, s, qg in circles:
            cg, sg = np.cos(qg), np.sin(qg)
            out[r] = np.arctan2(-sg * x[s] + cg * x[s + 1], cg * x[s] + sg * x[s + 1])
        return out

    return PointwiseConstraint(time, residual=residual, name="goal")


def velocity_goal(model: PlantModel, state_dim: int, time: float, goal_v) -> PointwiseConstraint:
    """v(time) = goal_v (torque mode), linear rows on the velocity coordinates."""
    from ..model.pointwise import euclidean_rows, linear_constraint

    return linear_constraint(
        time, euclidean_rows(goal_v, state_dim, model.embedding.position_dim), name="goal velocity"
    )


def joint_limit_penalty(model: PlantModel, state_dim: int) -> Optional[LinearPenalty]:
    """The plant's finite position limits as penalised rows (the module's docstring); None if it has none."""
    emb, plant = model.embedding, model.plant
    lo, hi = plant.GetPositionLowerLimits(), plant.GetPositionUpperLimits()
    A, b = [], []
    for blk in emb.blocks:
        i, s = blk.q_start, blk.x_start
        if blk.kind == "revolute" and np.isfinite(lo[i]) and np.isfinite(hi[i]):
            c, L = 0.5 * (lo[i] + hi[i]), 0.5 * (hi[i] - lo[i])
            if L >= np.pi:
                continue  # the whole circle: nothing to keep out
            r = np.zeros(state_dim)
            r[s], r[s + 1] = -np.cos(c), -np.sin(c)
            A.append(r)
            b.append(-np.cos(L))
        elif blk.kind == "prismatic":
            for bound, sign in ((hi[i], 1.0), (lo[i], -1.0)):
                if np.isfinite(bound):
                    r = np.zeros(state_dim)
                    r[s] = sign
                    A.append(r)
                    b.append(sign * bound)
    return LinearPenalty(np.array(A), np.array(b), name="joint limits") if A else None


def velocity_limit_penalty(model: PlantModel, state_dim: int, bounds=None) -> Optional[LinearPenalty]:
    """Torque mode: lower <= v <= upper as penalised rows on the velocity coordinates; ``bounds`` a
    scalar b (|v_i| <= b) or (lower, upper), by default the plant's finite velocity limits. None if
    there are none."""
    emb, plant = model.embedding, model.plant
    nv, Nq = emb.num_velocities, emb.position_dim
    lo, hi = resolve_bounds(bounds, plant.GetVelocityLowerLimits(), plant.GetVelocityUpperLimits(), nv)
    A, b = [], []
    for i in range(nv):
        for bound, sign in ((hi[i], 1.0), (lo[i], -1.0)):
            if np.isfinite(bound):
                r = np.zeros(state_dim)
                r[Nq + i] = sign
                A.append(r)
                b.append(sign * bound)
    return LinearPenalty(np.array(A), np.array(b), name="velocity limits") if A else None


def has_collision_pairs(model: PlantModel) -> bool:
    """Whether SceneGraph has any collision candidate pair after its filters."""
    return len(model.collision.query().inspector().GetCollisionCandidates()) > 0


def collision_penalty(
    model: PlantModel,
    state_dim: int,
    margin: float = 0.02,
    cutoff: float = 0.12,
    num_rows: int = 4,
    name: str = "collisions",
) -> SignedDistancePenalty:
    """Signed distances of the plant's collision geometry (robots/collision.py), through q(x_q)."""
    emb = model.embedding
    Nq = emb.position_dim

    def positions(X):
        return emb.positions(np.atleast_2d(X)[:, :Nq])

    def positions_jacobian(X):
        X = np.atleast_2d(X)
        D = np.zeros((X.shape[0], emb.num_positions, state_dim))
        D[:, :, :Nq] = emb.positions_jacobian(X[:, :Nq])
        return D

    return SignedDistancePenalty(model.collision, positions, positions_jacobian, margin, cutoff, num_rows, name)


def plant_problem(
    model: PlantModel,
    mode: str,
    start_q: np.ndarray,
    goal_q: Optional[np.ndarray],
    horizon: float,
    num_knots: int,
    start_v: Optional[np.ndarray] = None,
    goal_v: Optional[np.ndarray] = None,
    bounds=None,
    initial_guess=None,
    collisions: Optional[bool] = None,
    margin: float = 0.02,
    discretization: str = "midpoint",
    R: Optional[np.ndarray] = None,
    goal_rows: str = "angle",
    velocity_bounds=None,
    constraints: Optional[list] = None,
    goal_tolerance: Optional[float] = None,
    initialization: str = "auto",
    seed: int = 0,
    wrench_body: Optional[str] = None,
) -> Problem:
    """A rest-to-rest (or given-velocity) problem between two configurations of ``model``.

    Args:
        mode: "kinematic" (controls v), "torque" (controls the actuation) or "wrench" (controls
            the spatial force on ``wrench_body``, a floating body, in the world frame).
        start_q, goal_q: the plant's positions at 0 and at ``horizon``.
        start_v, goal_v: torque mode only; zero by default (goal_v None: zero too).
        bounds: velocity bounds (kinematic) or effort bounds (torque), as ``kinematic_system`` /
            ``torque_system`` take them.
        initial_guess: (X, U); None for the Problem's default (the chord projected on the manifold).
        collisions: add the signed-distance rows; None: when SceneGraph has collision candidates.
        R: the control weight of the cost (identity by default).
        goal_rows: "angle" or "tangent" for the circles' goal rows (the module's docstring).
        velocity_bounds: torque mode: penalised velocity rows (``velocity_limit_penalty``); by
            default the plant's finite velocity limits.
        goal_tolerance: the task's tolerance on the goal rows in the validation (``Problem.goal_tolerance``);
            by default ``TORQUE_GOAL_TOLERANCE`` in torque mode, where an open-loop replay drifts from
            the plan at a rate the discretisation's error bound does not capture, and None (that
            bound) in kinematic mode.
        constraints: pointwise constraints in place of the joint-space goal (``goal_q`` None), e.g.
            task-space goals and waypoints (robots/task_space.py), at increasing knot times; in
            torque mode the velocities at T are still ``goal_v`` (zero by default).
        initialization: the guess, when ``initial_guess`` is None, with a joint-space goal among
            obstacles: "plan" follows a route from OMPL's RRT-Connect (:func:`planned_route`,
            seeded from ``seed``), "straight" the Problem's default, and "auto" (default) plans
            only when the straight line in the positions is not clear of the margin (and falls
            back to it when the planner finds nothing). The positions follow the route at
            constant speed; in torque mode the velocities are its differences; the controls are
            fitted (model/guesses.py).
    """
    if mode not in MODES:
        raise ValueError(f"mode must be one of {MODES}, got {mode!r}")
    if initialization not in INITIALIZATIONS:
        raise ValueError(f"initialization must be one of {INITIALIZATIONS}, got {initialization!r}")
    for label, q in (("start_q", start_q), ("goal_q", goal_q)):
        if q is not None:
            check_positions(model, label, q)
    for label, v in (("start_v", start_v), ("goal_v", goal_v)):
        if v is not None and not np.all(np.isfinite(np.asarray(v, dtype=float))):
            raise ValueError(f"{label} = {np.asarray(v).tolist()} is not finite")
    if mode == "wrench" and wrench_body is None:
        raise ValueError("wrench_body: wrench mode needs the floating body the spatial force acts on")
    if mode != "wrench" and wrench_body is not None:
        raise ValueError(f"wrench_body = {wrench_body!r} is for mode 'wrench', not {mode!r}")
    if mode == "kinematic":
        system = kinematic_system(model, bounds)
    else:
        system = torque_system(model, bounds, wrench_body=wrench_body)
    emb, N = model.embedding, system.state_dim
    x0 = emb.embed(np.asarray(start_q, dtype=float).reshape(1, -1))[0]
    if goal_q is None and not constraints:
        raise ValueError("goal_q: give the goal configuration, or constraints (e.g. a task-space goal)")
    if mode == "kinematic" and (start_v is not None or goal_v is not None):
        raise ValueError("start_v and goal_v: kinematic mode has no velocity state (the velocities are the controls)")
    goals = list(constraints or [])
    if mode in SECOND_ORDER:
        nv = emb.num_velocities
        v0 = np.zeros(nv) if start_v is None else np.asarray(start_v, dtype=float).reshape(nv)
        x0 = np.concatenate([x0, v0])
        vg = np.zeros(nv) if goal_v is None else goal_v
        if goal_q is not None:
            goals.append(joint_goal(model, goal_q, N, horizon, vg, goal_rows))
        else:
            goals.append(velocity_goal(model, N, horizon, vg))
    elif goal_q is not None:
        goals.append(joint_goal(model, goal_q, N, horizon, None, goal_rows))
    penalties = []
    if collisions or (collisions is None and has_collision_pairs(model)):
        penalties.append(collision_penalty(model, N, margin))
        for label, q in (("start_q", start_q), ("goal_q", goal_q)):
            if q is not None:
                model.collision.require_clear(label, np.asarray(q, dtype=float), np.asarray(q, dtype=float), margin)
    limits = joint_limit_penalty(model, N)
    if limits is not None:
        penalties.append(limits)
    if mode in SECOND_ORDER:
        speeds = velocity_limit_penalty(model, N, velocity_bounds)
        if speeds is not None:
            penalties.append(speeds)
    elif velocity_bounds is not None:
        raise ValueError("velocity_bounds: in kinematic mode the velocities are the controls; give them as bounds")
    route = None
    colliding = any(isinstance(p, SignedDistancePenalty) for p in penalties)
    if initial_guess is None and goal_q is not None and initialization != "straight" and colliding:
        start, goal = np.asarray(start_q, dtype=float), np.asarray(goal_q, dtype=float)
        plannable = _plain_coordinates(model)  # "auto" plans only where RRT-Connect can (no quaternion)
        if initialization == "plan" or (plannable and not straight_line_clear(model, start, goal, margin)):
            speeds = system.control_set.upper if mode == "kinematic" else model.plant.GetVelocityUpperLimits()
            route = planned_route(model, start, goal, margin, seed, horizon, speeds)
            if route is None and initialization == "plan":
                raise ValueError(
                    f"initialization = 'plan': RRT-Connect found no route from start_q to goal_q clear of the "
                    f"margin {margin} m within {PLAN_TIME_LIMIT:g} s that the joints can follow in the "
                    f"horizon {horizon:g} s at their speed bounds"
                )
    if route is not None:
        initial_guess = route_guess(model, system, route, horizon, num_knots, x0, mode)
    problem = Problem(
        system,
        horizon,
        num_knots,
        x0,
        goals,
        cost=Cost(R=R),
        penalties=penalties,
        initial_guess=initial_guess,
        discretization=discretization,
        goal_tolerance=TORQUE_GOAL_TOLERANCE if goal_tolerance is None and mode in SECOND_ORDER else goal_tolerance,
    )
    return problem


INITIALIZATIONS = ("auto", "plan", "straight")
PLAN_TIME_LIMIT = 5.0  # s: RRT-Connect's budget for one route
# the clearances beyond the margin a route is planned with, as fractions of the margin, the
# largest first, each with a third of the budget: a clearance keeps the SCP's start strictly
# clear, and a robot with a pair always a little beyond the margin (a UR10's forearm and wrist)
# has room only with less of it
PLAN_CLEARANCES = (0.5, 0.25, 0.0)
PLAN_STEP = 0.05  # rad or m: the spacing of the checks along a route, in the max-norm


def _plain_coordinates(model: PlantModel) -> bool:
    plant = model.plant
    return plant.num_positions() == plant.num_velocities()


def straight_line_clear(model: PlantModel, start: np.ndarray, goal: np.ndarray, margin: float) -> bool:
    """Every configuration on the segment start-goal, its ends and PLAN_STEP apart, keeps ``margin``."""
    from .sampling_planner import segment_free

    clear = lambda q: _clear(model, q, margin)
    return clear(start) and clear(goal) and segment_free(start, goal, clear, PLAN_STEP)


def route_duration(route: np.ndarray, speeds: np.ndarray) -> float:
    """The least time in which joints bounded by ``speeds`` follow ``route`` vertex to vertex:
    sum over its segments of max_j |dq_j| / speeds_j (inf where a joint that moves has no speed)."""
    speeds = np.asarray(speeds, dtype=float)
    with np.errstate(divide="ignore", invalid="ignore"):
        per = np.abs(np.diff(route, axis=0)) / speeds
    per = np.where(np.abs(np.diff(route, axis=0)) == 0.0, 0.0, per)
    return float(np.sum(np.max(per, axis=1)))


def planned_route(
    model: PlantModel,
    start: np.ndarray,
    goal: np.ndarray,
    margin: float,
    seed: int = 0,
    horizon: Optional[float] = None,
    speeds: Optional[np.ndarray] = None,
) -> Optional[np.ndarray]:
    """A polyline of the plant's positions from start to goal, clear of ``margin`` and more (the
    model's own collision geometry and filters; PLAN_CLEARANCES), within the joint limits, from
    OMPL's RRT-Connect; None when none is found in PLAN_TIME_LIMIT. With ``horizon`` and
    ``speeds`` (the joints' speed bounds, finite where they matter), a route the joints cannot
    follow in the horizon (:func:`route_duration`) is planned again from the next seed: a guess
    that must outrun the bounds leaves the SCP infeasible dynamics it cannot meet.

    The positions must be plain coordinates (no quaternion: weld a floating base). Each is
    searched within its limits and at most half a turn beyond the start and the goal."""
    from .sampling_planner import route_seeds, rrt_connect

    if not _plain_coordinates(model):
        raise ValueError(
            "initialization = 'plan': the plant's positions include a quaternion (a floating base); "
            "weld it (--weld-base) or give initialization = 'straight'"
        )
    plant = model.plant
    # within the limits and at most half a turn beyond the start and the goal: a UR10's +-2 pi
    # limits are two turns of the same configurations, four times the volume to search
    lower = np.maximum(plant.GetPositionLowerLimits(), np.minimum(start, goal) - np.pi)
    upper = np.minimum(plant.GetPositionUpperLimits(), np.maximum(start, goal) + np.pi)
    seeds = route_seeds(seed, len(PLAN_CLEARANCES))
    ends = (start, goal)
    for fraction, plan_seed in zip(PLAN_CLEARANCES, seeds):
        vertex, edge = margin * (1.0 + fraction), margin * (1.0 + 0.5 * fraction)
        # the ends need only the margin (require_clear checked them): the route leaves them at once
        point_free = lambda q, d=vertex: _clear(model, q, d) or any(np.array_equal(q, e) for e in ends)
        route = rrt_connect(
            start,
            goal,
            lower,
            upper,
            point_free,
            PLAN_STEP,
            int(plan_seed),
            PLAN_TIME_LIMIT / len(PLAN_CLEARANCES),
            edge_free=lambda q, d=edge: _clear(model, q, d),
        )
        if route is None:
            continue
        if horizon is None or speeds is None or route_duration(route, speeds) <= horizon:
            return route
    return None


def _clear(model: PlantModel, q: np.ndarray, distance: float) -> bool:
    return model.collision.min_distance(q, distance + 0.05) >= distance


def route_guess(
    model: PlantModel, system, route: np.ndarray, horizon: float, num_knots: int, x0: np.ndarray, mode: str
) -> tuple[np.ndarray, np.ndarray]:
    """(X, U): the positions along ``route`` at constant speed (by arc length), embedded; in
    torque mode the velocities their central differences (the start's and zero at the ends); the
    controls fitted to the knots (model/guesses.py)."""
    from ..model.guesses import fit_controls
    from .roadmap import polyline_at

    times = np.linspace(0.0, horizon, num_knots)
    Q = polyline_at(route, times / horizon)
    X = model.embedding.embed(Q)
    if mode in SECOND_ORDER:
        V = np.gradient(Q, times, axis=0)
        V[0], V[-1] = x0[X.shape[1] :], 0.0
        X = np.concatenate([X, V], axis=1)
    X[0] = x0
    return X, fit_controls(system, X, np.diff(times))
