"""Collision-free routes from a sampling planner: OMPL's RRT-Connect and its path simplification.

A local method converges to a clear trajectory only from a guess in the right homotopy class
(escp_drake/robots/roadmap.py says why), so the guesses of the robots' problems follow a route
that a sampling planner finds in the space of the plant's positions (joint angles, a flyer's
position), with the plant's own collision model, margin and filters behind ``point_free``.

RRT-Connect (Kuffner and LaValle, 2000) grows a tree from each end towards random samples and
joins them; OMPL's ``simplifySolution`` then shortcuts and smooths the path. OMPL checks a
motion at states ``step`` apart in the Euclidean norm (so at most ``step`` apart in every
coordinate); the returned polyline is checked again here at that spacing in the max-norm, so
that a route is returned only if every point on it, as the guesses sample it, is free.

Determinism: OMPL's random numbers are seeded from ``seed`` before each plan; with OMPL 2.0.1 a
new planner draws from that seed, so one seed gives one route whatever ran before in the process.
A plan that runs out of ``time_limit`` before the trees meet returns None.
"""

from __future__ import annotations

from typing import Callable, Optional

import numpy as np

INSTALL_HINT = "the sampling planner needs OMPL: pip install ompl==2.0.1"


def _ompl():
    try:
        from ompl import base, geometric, util
    except ImportError:
        raise ValueError(INSTALL_HINT) from None
    return base, geometric, util


def route_seeds(seed: int, count: int = 1) -> np.ndarray:
    """``count`` OMPL seeds for instance ``seed``: drawn from numpy's generator on [seed, 7], the
    stream the roadmaps draw from, so that an instance's routes do not follow its seed's digits."""
    return np.random.default_rng([seed, 7]).integers(2**31, size=count)


def available() -> bool:
    """True when OMPL can be imported here."""
    try:
        _ompl()
    except ValueError:
        return False
    return True


def rrt_connect(
    a: np.ndarray,
    b: np.ndarray,
    lower: np.ndarray,
    upper: np.ndarray,
    point_free: Callable[[np.ndarray], bool],
    step: float,
    seed: int,
    time_limit: float = 5.0,
    simplify: bool = True,
    edge_free: Optional[Callable[[np.ndarray], bool]] = None,
) -> Optional[np.ndarray]:
    """A polyline (n, d) from a to b within [lower, upper] whose vertices are ``point_free`` and
    whose points ``step`` apart (max-norm) are ``edge_free`` (default: ``point_free``; a looser
    test, as the roadmap's, keeps a check at other points than OMPL's from failing a route on a
    hair), or None when none was found within ``time_limit`` seconds.

    ``a`` and ``b`` must be free and within the bounds (ValueError otherwise, naming which)."""
    a, b = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
    lower, upper = np.asarray(lower, dtype=float), np.asarray(upper, dtype=float)
    d = a.size
    if b.shape != (d,) or lower.shape != (d,) or upper.shape != (d,):
        raise ValueError(f"rrt_connect: a, b, lower and upper must have {d} entries")
    if not (np.isfinite(lower).all() and np.isfinite(upper).all() and np.all(lower < upper)):
        raise ValueError("rrt_connect: the bounds must be finite with lower < upper")
    if not (np.isfinite(step) and step > 0 and np.isfinite(time_limit) and time_limit > 0):
        raise ValueError(f"rrt_connect: step and time_limit must be > 0, got {step!r} and {time_limit!r}")
    for name, p in (("start", a), ("goal", b)):
        if np.any(p < lower) or np.any(p > upper):
            raise ValueError(f"rrt_connect: the {name} {np.round(p, 4)} is outside the bounds")
        if not point_free(p):
            raise ValueError(f"rrt_connect: the {name} {np.round(p, 4)} is not free")
    edge_free = point_free if edge_free is None else edge_free
    if segment_free(a, b, point_free, step):
        return np.array([a, b])
    base, geometric, util = _ompl()
    level = util.getLogLevel()
    util.setLogLevel(util.LogLevel.LOG_NONE)  # OMPL's progress lines, and its warning on re-seeding
    try:
        util.RNG.setSeed(int(seed) % (2**32 - 1) + 1)
        space = base.RealVectorStateSpace(d)
        bounds = base.RealVectorBounds(d)
        for i in range(d):
            bounds.setLow(i, float(lower[i]))
            bounds.setHigh(i, float(upper[i]))
        space.setBounds(bounds)
        setup = geometric.SimpleSetup(space)
        setup.setStateValidityChecker(lambda s: bool(point_free(np.array([s[i] for i in range(d)]))))
        info = setup.getSpaceInformation()
        info.setStateValidityCheckingResolution(min(1.0, step / space.getMaximumExtent()))
        start, goal = space.allocState(), space.allocState()
        for i in range(d):
            start[i], goal[i] = float(a[i]), float(b[i])
        setup.setStartAndGoalStates(start, goal)
        setup.setPlanner(geometric.RRTConnect(info))
        solved = setup.solve(float(time_limit))
        if not (bool(solved) and setup.haveExactSolutionPath()):
            return None
        if simplify:
            setup.simplifySolution()
        path = setup.getSolutionPath()
        route = np.array([[path.getState(k)[i] for i in range(d)] for k in range(path.getStateCount())])
        setup.clear()
    finally:
        util.setLogLevel(level)
    route[0], route[-1] = a, b
    if not all(segment_free(p, q, edge_free, step) for p, q in zip(route[:-1], route[1:])):
        return None
    return route


def segment_free(p: np.ndarray, q: np.ndarray, point_free: Callable[[np.ndarray], bool], step: float) -> bool:
    """Every point of the segment p-q strictly between its ends, ``step`` apart in the max-norm, is free."""
    n = max(2, int(np.ceil(np.abs(q - p).max() / step)) + 1)
    return all(point_free(p + s * (q - p)) for s in np.linspace(0.0, 1.0, n)[1:-1])
