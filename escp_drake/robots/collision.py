"""Obstacle and self-collision avoidance as penalised signed distances from Drake's SceneGraph.

For each knot the plant's positions are set from the embedded state, and
``QueryObject.ComputeSignedDistancePairwiseClosestPoints(cutoff)`` returns every geometry
pair closer than the cut-off with its witness points C_a, C_b and the unit normal n_BA
(from B to A). Each such pair is one penalised row g = margin - phi <= 0.

The signed-distance chain rule (exact for sphere-sphere and sphere-box pairs):

    d phi / d q  = n_BA_W . (J_v^{C_a}(q) - J_v^{C_b}(q))          (witness points fixed on their bodies)
    d phi / d x  = (d phi / d q) (d q / d x)

where J_v^{C} = d p_WC / d qdot is the translational velocity Jacobian of the witness point
(``CalcJacobianTranslationalVelocity``; anchored geometry has none) and dq/dx is the model's
map from the embedded state to the plant's positions: for a joint on a circle,
q_i = atan2(y_i, x_i), so dq_i/dx_i = -y_i / (x_i^2 + y_i^2) and dq_i/dy_i = x_i / (x_i^2 + y_i^2).
Off the circle this is the gradient of the angle the plant sees, which is what keeps the
penalty consistent with the embedding (the manifold is never imposed).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable

import numpy as np
from pydrake.multibody.tree import JacobianWrtVariable

from ..model.penalty import PenaltyBase

PositionsFn = Callable[[np.ndarray], np.ndarray]  # X (K, N) -> Q (K, nq)
PositionsJacobianFn = Callable[[np.ndarray], np.ndarray]  # X (K, N) -> dQ/dX (K, nq, N)


class CollisionModel:
    """A MultibodyPlant + SceneGraph diagram kept alive with its contexts, for distance queries.

    ``plant`` must be finalised and connected to ``scene_graph`` inside ``diagram``.
    """

    def __init__(self, diagram, plant, scene_graph):
        self.diagram, self.plant, self.scene_graph = diagram, plant, scene_graph
        self.context = diagram.CreateDefaultContext()
        self.plant_context = plant.GetMyMutableContextFromRoot(self.context)
        self.sg_context = scene_graph.GetMyContextFromRoot(self.context)
        self._query_port = scene_graph.get_query_output_port()
        self._frames: dict = {}  # geometry id -> (body frame or None, R_BG, p_BG)
        self._world = plant.world_frame()  # fetched once: a pybind call per use costs more than the use

    def query(self):
        return self._query_port.Eval(self.sg_context)

    def _frame_of(self, geometry_id, inspector):
        """(body frame or None when anchored, R_BG, p_BG) of a geometry, cached as numpy arrays."""
        cached = self._frames.get(geometry_id)
        if cached is None:
            body = self.plant.GetBodyFromFrameId(inspector.GetFrameId(geometry_id))
            anchored = body is None or body.index() == self.plant.world_body().index()
            X_BG = inspector.GetPoseInFrame(geometry_id)
            cached = (None if anchored else body.body_frame(), X_BG.rotation().matrix(), X_BG.translation())
            self._frames[geometry_id] = cached
        return cached

    def signed_distances(self, q: np.ndarray, cutoff: float, with_gradient: bool = True, nearest: int | None = None):
        """Pairs within ``cutoff`` at positions q: (distances (n,), gradients d phi/dq (n, nq), pair ids).

        With ``nearest``, only the ``nearest`` closest pairs are returned (closest first), and
        only their gradients are computed.
        """
        plant, ctx = self.plant, self.plant_context
        plant.SetPositions(ctx, q)
        qo = self.query()
        pairs = qo.ComputeSignedDistancePairwiseClosestPoints(cutoff)
        # This runs once per knot per iteration: plain Python sorting and cached numpy poses
        # (cheaper than RigidTransform products through pybind) keep it cheap.
        if nearest is not None and len(pairs) > 1:
            pairs = sorted(pairs, key=lambda p: p.distance)[:nearest]
        dist = np.array([p.distance for p in pairs])
        grad = np.zeros((len(pairs), plant.num_positions()))
        names = [(p.id_A, p.id_B) for p in pairs]
        if not with_gradient:
            return dist, grad, names
        inspector = qo.inspector()
        for i, p in enumerate(pairs):
            grad[i] = self._gradient(p, inspector)
        return dist, grad, names

    def _gradient(self, p, inspector) -> np.ndarray:
        """d phi / dq of one SignedDistancePair at the plant's current positions (the chain rule above)."""
        return self._gradient_on(p, self._frame_of(p.id_A, inspector), self._frame_of(p.id_B, inspector))

    def _gradient_on(self, p, frame_A, frame_B) -> np.ndarray:
        """``_gradient`` with the two geometries' (body frame, R_BG, p_BG) already looked up."""
        plant, ctx, world, kqdot = self.plant, self.plant_context, self._world, JacobianWrtVariable.kQDot
        n = p.nhat_BA_W
        grad = np.zeros(plant.num_positions())
        frame, R, t = frame_A
        if frame is not None:
            grad += n @ plant.CalcJacobianTranslationalVelocity(ctx, kqdot, frame, R @ p.p_ACa + t, world, world)
        frame, R, t = frame_B
        if frame is not None:
            grad -= n @ plant.CalcJacobianTranslationalVelocity(ctx, kqdot, frame, R @ p.p_BCb + t, world, world)
        return grad

    def pair_distance(self, q: np.ndarray, pair: tuple) -> tuple[float, np.ndarray]:
        """Signed distance and d phi / dq of the geometry pair (id_A, id_B) at positions q."""
        self.plant.SetPositions(self.plant_context, q)
        qo = self.query()
        p = qo.ComputeSignedDistancePairClosestPoints(*pair)
        return p.distance, self._gradient(p, qo.inspector())

    def pair_gradient_differences(self, q: np.ndarray, pair: tuple, eps: float) -> tuple[np.ndarray, np.ndarray]:
        """(d phi / dq at q, D) with row j of D the one-sided difference (grad(q + eps e_j) - grad(q)) / eps,
        for the positions j that phi depends on, and zero for the others.

        phi depends on q_j only if q_j moves one of the pair's bodies: otherwise column j of both
        witness points' Jacobians is zero (Drake's are exact there), and so is grad_j. A pair between an
        obstacle and the arm's third link reads three of the seven joints.
        """
        plant, ctx = self.plant, self.plant_context
        plant.SetPositions(ctx, q)
        qo = self.query()
        inspector = qo.inspector()
        frames = (self._frame_of(pair[0], inspector), self._frame_of(pair[1], inspector))
        grad = self._gradient_on(qo.ComputeSignedDistancePairClosestPoints(*pair), *frames)
        D = np.zeros((q.size, q.size))
        for j in np.flatnonzero(grad):
            qj = q.copy()
            qj[j] += eps
            plant.SetPositions(ctx, qj)
            D[j] = (self._gradient_on(self.query().ComputeSignedDistancePairClosestPoints(*pair), *frames) - grad) / eps
        return grad, D

    def geometry_name(self, geometry_id) -> str:
        return self.query().inspector().GetName(geometry_id)

    def min_distance(self, q: np.ndarray, cutoff: float = 10.0) -> float:
        dist, _, _ = self.signed_distances(q, cutoff, with_gradient=False)
        return float(dist.min()) if dist.size else cutoff

    def _named(self, geometry_id, inspector) -> str:
        """ "link 'L' (geometry 'G')" for a robot's geometry, "the scene's 'G'" for an anchored one."""
        body = self.plant.GetBodyFromFrameId(inspector.GetFrameId(geometry_id))
        name = repr(inspector.GetName(geometry_id))
        if body is None or body.index() == self.plant.world_body().index():
            return f"the scene's {name}"
        return f"link {body.name()!r} (geometry {name})"

    def require_clear(self, name: str, value: np.ndarray, q: np.ndarray, margin: float) -> None:
        """ValueError naming ``name`` and the closest pair of geometries when positions q are closer
        than ``margin``: "in collision" when they touch or overlap, "within the margin" when only
        the margin is not kept (the message then says how to ask for less)."""
        dist, _, ids = self.signed_distances(q, max(10.0, 2.0 * margin), with_gradient=False)
        if not dist.size or float(dist.min()) >= margin:
            return
        i = int(np.argmin(dist))
        inspector = self.query().inspector()
        pair = " and ".join(self._named(g, inspector) for g in ids[i])
        d = float(dist[i])
        if d < 0.0:
            raise ValueError(f"{name} = {np.round(value, 4)} is in collision: {pair} overlap by {-d:.4f} m")
        raise ValueError(
            f"{name} = {np.round(value, 4)} is not in collision, but within the margin: {pair} are {d:.4f} m apart, "
            f"less than the margin {margin} m (a smaller margin, --margin on the command line, allows it)"
        )


@dataclass
class SignedDistancePenalty(PenaltyBase):
    """Rows g = margin - phi for the ``num_rows`` closest pairs within ``cutoff`` at each knot, and
    (``between_knots``) at that many states between each two knots, so that the trajectory is
    clear along its intervals, not only at its knots.

    Implements :class:`escp_drake.model.penalty.StateConstraintPenalty`. Rows beyond the pairs found
    are inactive (g = margin - cutoff < 0, zero gradient). The acceptance ratio compares the
    penalty knot by knot, so the pairs behind the rows may differ between evaluations.
    """

    model: CollisionModel
    positions: PositionsFn
    positions_jacobian: PositionsJacobianFn
    margin: float = 0.02
    cutoff: float = 0.15
    num_rows: int = 12
    name: str = "signed distance"
    between_knots: int = 1  # rows at the interval's midpoint too (escp_drake/transcription/between_knots.py)
    has_pair_queries = True  # evaluate_pairs
    has_pair_hessians = True  # pair_hessians, through the positions (for plain coordinates)

    def __post_init__(self) -> None:
        if not (np.isfinite(self.margin) and self.margin >= 0):
            raise ValueError(f"penalty {self.name!r}: margin must be finite and >= 0, got {self.margin!r}")
        if not (np.isfinite(self.cutoff) and self.cutoff > self.margin):
            raise ValueError(f"penalty {self.name!r}: cutoff must exceed margin = {self.margin}, got {self.cutoff!r}")
        if int(self.num_rows) < 1:
            raise ValueError(f"penalty {self.name!r}: num_rows must be >= 1, got {self.num_rows!r}")
        if (
            isinstance(self.between_knots, bool)
            or not isinstance(self.between_knots, (int, np.integer))
            or self.between_knots < 0
        ):
            raise ValueError(
                f"penalty {self.name!r}: between_knots must be an integer >= 0, got {self.between_knots!r}"
            )

    @property
    def violation_slack(self) -> float:
        """How far a row may exceed 0 before the constraint itself (phi >= 0) fails: the margin."""
        return float(self.margin)

    def evaluate(self, X: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        return self.evaluate_labelled(X)[:2]

    def evaluate_within(self, X: np.ndarray, within: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``evaluate``, where a row whose value at knot k is below -within[k] may read as unused:
        only the pairs closer than margin + within[k] (and the cut-off) are queried. The SCP
        asks for the rows its next LEOCP can use, which late in a solve are those within a few
        centimetres, far fewer than within the cut-off."""
        return self.evaluate_labelled(X, within)[:2]

    def evaluate_labelled(
        self, X: np.ndarray, within: np.ndarray | None = None, with_gradient: bool = True
    ) -> tuple[np.ndarray, np.ndarray, list]:
        """``evaluate`` (``evaluate_within`` with ``within``), and each row's geometry pair per knot
        (None for an unused row): the rows are the nearest pairs in order, so a row's pair may
        change between states. Without ``with_gradient`` the gradients are left at zero (a third
        of the time of a query is the witness points' Jacobians)."""
        K, N = X.shape
        P = self.num_rows
        Q = self.positions(X)
        dQ = self.positions_jacobian(X) if with_gradient else None
        G = np.full((K, P), self.margin - self.cutoff)
        J = np.zeros((K, P, N))
        cutoff = (
            np.full(K, self.cutoff)
            if within is None
            else np.minimum(self.cutoff, self.margin + np.broadcast_to(within, (K,)))
        )
        labels = []
        for k in range(K):
            dist, grad, pairs = self.model.signed_distances(Q[k], float(cutoff[k]), with_gradient, nearest=P)
            n = dist.size
            G[k, :n] = self.margin - dist
            if with_gradient:
                J[k, :n] = -grad @ dQ[k]
            labels.append(list(pairs) + [None] * (P - n))
        return G, J, labels

    def evaluate_pairs(self, X: np.ndarray, pairs: list) -> tuple[np.ndarray, np.ndarray]:
        """g = margin - phi and dg/dx of the geometry pair ``pairs[i]`` (a label of
        ``evaluate_labelled``) at each state X[i]: one pair per query, whatever its rank."""
        Q = self.positions(X)
        dQ = self.positions_jacobian(X)
        g = np.empty(X.shape[0])
        J = np.empty(X.shape)
        for i, pair in enumerate(pairs):
            d, grad = self.model.pair_distance(Q[i], pair)
            g[i], J[i] = self.margin - d, -grad @ dQ[i]
        return g, J

    @property
    def num_positions(self) -> int:
        return self.model.plant.num_positions()

    @property
    def positions_are_coordinates(self) -> bool:
        """True when any q is a configuration (no unit quaternion among the positions), so that
        ``pair_hessians`` may perturb them one by one."""
        return self.model.plant.num_positions() == self.model.plant.num_velocities()

    def pair_hessians_cheaper(self, coordinates: int) -> bool:
        """Differences in the plant's positions are cheaper than in the ``coordinates`` state
        coordinates the rows read when there are fewer positions (the arm's 7 angles against 14)
        and they can be perturbed one by one."""
        return self.num_positions < coordinates and self.positions_are_coordinates

    def pair_hessians(self, X: np.ndarray, pairs: list, eps: float) -> np.ndarray:
        """d^2 g / dx^2 (n, N, N) of the geometry pair ``pairs[i]`` at each state X[i], through the
        plant's positions q = q(x):

            d^2 g / dx^2 = -(dq/dx)' (d^2 phi / dq^2) (dq/dx) - sum_j (d phi / dq_j) d^2 q_j / dx^2

        d^2 phi / dq^2 by one-sided differences of the pair's gradient in q (one query per
        position the pair depends on: at most 7 for the arm's 14 state coordinates, which halves
        the queries of differences in x; see ``CollisionModel.pair_gradient_differences``),
        d^2 q_j / dx^2 by central differences of ``positions_jacobian`` (no query).
        The positions are perturbed one by one: for plain coordinates only (joint angles; see
        ``positions_are_coordinates``).
        """
        n, N = X.shape
        Q, dQ = self.positions(X), self.positions_jacobian(X)  # (n, nq), (n, nq, N)
        nq = Q.shape[1]
        Hq = np.empty((n, nq, nq))
        grad = np.empty((n, nq))
        for i, pair in enumerate(pairs):
            grad[i], Hq[i] = self.model.pair_gradient_differences(Q[i], pair, eps)
        Hq = 0.5 * (Hq + np.transpose(Hq, (0, 2, 1)))
        # d^2 q_j / dx_a dx_b: row b of the difference of dq_j/dx_a along x_b
        h = 1e-6
        Xp = np.repeat(X, 2 * N, axis=0)
        e = np.tile(np.concatenate([np.arange(N), np.arange(N)]), n)
        Xp[np.arange(2 * n * N), e] += np.tile(np.concatenate([np.full(N, h), np.full(N, -h)]), n)
        dQp = self.positions_jacobian(Xp).reshape(n, 2, N, nq, N)
        d2q = (dQp[:, 0] - dQp[:, 1]) / (2.0 * h)  # (n, b, j, a)
        H = -np.einsum("nja,njk,nkb->nab", dQ, Hq, dQ) - np.einsum("nj,nbja->nab", grad, d2q)
        return 0.5 * (H + np.transpose(H, (0, 2, 1)))

    def min_distance(self, X: np.ndarray, cutoff: float = 10.0) -> float:
        """The smallest signed distance over the knots of X (any pair, up to ``cutoff``)."""
        Q = self.positions(X)
        return float(min(self.model.min_distance(q, cutoff) for q in Q))
