"""A lazy probabilistic roadmap: collision-free initial guesses for the robots in their scenes.

E-SCP, like every local method compared here, converges to a collision-free trajectory only
from a guess in the right homotopy class: from a straight line through an obstacle it can
stay stuck inside it (the penalty's gradient pushes the knots out on both sides), which is
how most failed instances failed. The benchmark's instances therefore start, for every
method alike, from a route this planner finds (the straight line remains an option).
"""

from __future__ import annotations

import heapq
from typing import Callable, Optional

import numpy as np


def lazy_prm(
    a: np.ndarray,
    b: np.ndarray,
    sample: Callable[[], np.ndarray],
    point_free: Callable[[np.ndarray], bool],
    edge_point_free: Callable[[np.ndarray], bool],
    step: float,
    nodes: int = 400,
    neighbours: int = 8,
    max_tries: int = 20,
) -> Optional[np.ndarray]:
    """A polyline from a to b whose points are all free, or None.

    ``nodes`` samples with ``point_free``; each joined to its ``neighbours`` nearest
    (Euclidean); Dijkstra as if every edge were free, then the path's edges checked
    (``edge_point_free`` every ``step`` along them, in the max-norm) and the first blocked one
    dropped, until a path checks out; last, shortcuts where a straight segment is free.
    Deterministic when ``sample`` is.
    """
    pts = [np.asarray(a, dtype=float), np.asarray(b, dtype=float)]
    for _ in range(max_tries * nodes):
        if len(pts) >= nodes + 2:
            break
        p = sample()
        if point_free(p):
            pts.append(p)
    P = np.array(pts)
    # nearest neighbours a block of rows at a time: the whole distance matrix of a large
    # roadmap does not fit in memory (docs/benchmarks.md, "Measurements behind the code")
    adj = [set() for _ in range(len(P))]
    length: dict = {}  # (i, j) -> |P_i - P_j|, both ways
    for i0 in range(0, len(P), 256):
        D = np.linalg.norm(P[i0 : i0 + 256, None] - P[None], axis=2)
        for r, row in enumerate(np.argsort(D, axis=1)[:, 1 : neighbours + 1]):
            i = i0 + r
            for j in row:
                j = int(j)
                adj[i].add(j)
                adj[j].add(i)
                length[(i, j)] = length[(j, i)] = float(D[r, j])
    checked: dict = {}

    def free(i: int, j: int) -> bool:
        key = (min(i, j), max(i, j))
        if key not in checked:
            n = max(2, int(np.ceil(np.abs(P[j] - P[i]).max() / step)) + 1)
            checked[key] = all(edge_point_free(P[i] + s * (P[j] - P[i])) for s in np.linspace(0, 1, n)[1:-1])
        return checked[key]

    def shortest() -> Optional[list]:
        dist, prev, heap, done = {0: 0.0}, {0: None}, [(0.0, 0)], set()
        while heap:
            d, i = heapq.heappop(heap)
            if i in done:
                continue
            done.add(i)
            if i == 1:
                path = [1]
                while prev[path[-1]] is not None:
                    path.append(prev[path[-1]])
                return path[::-1]
            for j in adj[i]:
                nd = d + length[(i, j)]
                if j not in done and nd < dist.get(j, np.inf):
                    dist[j], prev[j] = nd, i
                    heapq.heappush(heap, (nd, j))
        return None

    for _ in range(40 * nodes):
        path = shortest()
        if path is None:
            return None
        bad = next(((i, j) for i, j in zip(path[:-1], path[1:]) if not free(i, j)), None)
        if bad is None:
            break
        adj[bad[0]].discard(bad[1])
        adj[bad[1]].discard(bad[0])
    else:
        return None
    out, i = [path[0]], 0
    while i < len(path) - 1:
        j = len(path) - 1
        while j > i + 1 and not free(path[i], path[j]):
            j -= 1
        out.append(path[j])
        i = j
    return P[out]


def polyline_at(points: np.ndarray, s: np.ndarray) -> np.ndarray:
    """Points at arc-length fractions s in [0, 1] along the polyline ``points`` (P, n)."""
    seg = np.linalg.norm(np.diff(points, axis=0), axis=1)
    cum = np.concatenate([[0.0], np.cumsum(seg)])
    if cum[-1] == 0.0:
        return np.repeat(points[:1], len(s), axis=0)
    return np.stack([np.interp(s * cum[-1], cum, points[:, i]) for i in range(points.shape[1])], axis=1)
