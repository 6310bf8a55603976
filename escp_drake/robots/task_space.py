"""Task-space constraints: a frame of the plant at a position, an orientation or a pose at a time.

For a frame F of the plant and the embedded state x, with q = q(x) (robots/plant_embedding.py):

- position rows  g_p(x) = p_WF(q) - p_target,  dg_p/dx = J_v(q) dq/dx, with J_v = d p_WF / d qdot
  (``CalcJacobianTranslationalVelocity`` in ``kQDot``, exact, also for a quaternion's four
  coordinates);
- orientation rows  g_R(x) = vec(conj(q_target) * q_WF(q)), the vector part of the quaternion
  from the target to the frame's attitude: zero exactly at R_WF = R_target (either sign of the
  quaternion is the same rotation), one row per rotational degree of freedom. Its derivative
  follows q_WF' = 1/2 (0, w_WF) * q_WF, with w_WF = J_w(q) qdot (``CalcJacobianAngularVelocity``):
  dg_R/dq_j = vec(conj(q_target) * 1/2 (0, J_w e_j) * q_WF).

Each is a :class:`PointwiseConstraint` with its own exact Jacobian; at several times they are
task-space waypoints.
"""

from __future__ import annotations

from typing import Optional

import numpy as np

from ..model.pointwise import PointwiseConstraint
from .plant_embedding import _left_product_matrix
from .plant_system import PlantModel


def _quat_product_left(a: np.ndarray) -> np.ndarray:
    """P(a) (4, 4) with a * b = P(a) b (Hamilton, (w, x, y, z))."""
    w, x, y, z = a
    return np.array([[w, -x, -y, -z], [x, w, -z, y], [y, z, w, -x], [z, -y, x, w]])


def check_reach(model: PlantModel, F, target: np.ndarray) -> None:
    """A ValueError when ``target`` is farther from the chain's first moving joint than the chain can
    reach: the sum of the distances between the joints' origins (at the default positions) up to
    the frame F, plus each prismatic joint's travel. A chain with a floating joint or an unlimited
    prismatic joint reaches anywhere."""
    plant = model.plant
    ctx = plant.CreateDefaultContext()
    world = plant.world_frame()
    parent_joint = {}
    for index in plant.GetJointIndices():
        joint = plant.get_joint(index)
        parent_joint[joint.child_body().index()] = joint
    points, travel = [plant.CalcRelativeTransform(ctx, world, F).translation()], 0.0
    first = None
    body = F.body()
    while body.index() in parent_joint:
        joint = parent_joint[body.index()]
        if joint.num_positions() > 1:
            return  # a floating (or planar) joint: no bound on the reach
        if joint.num_positions() == 1:
            if joint.type_name() == "prismatic":
                lo, hi = joint.position_lower_limits()[0], joint.position_upper_limits()[0]
                if not (np.isfinite(lo) and np.isfinite(hi)):
                    return
                travel += max(abs(lo), abs(hi))
            points.append(plant.CalcRelativeTransform(ctx, world, joint.frame_on_child()).translation())
            first = joint
        body = joint.parent_body()
    if first is None:
        return
    reach = float(sum(np.linalg.norm(a - b) for a, b in zip(points[:-1], points[1:]))) + travel
    distance = float(np.linalg.norm(target - points[-1]))
    if distance > reach * (1 + 1e-9) + 1e-12:
        raise ValueError(
            f"the target {np.round(target, 4).tolist()} is {distance:.3f} m from joint {first.name()!r}, beyond the "
            f"reach of the chain to {F.name()!r} ({reach:.3f} m): it cannot be reached"
        )


def frame_constraint(
    model: PlantModel,
    frame: str,
    time: float,
    position: Optional[np.ndarray] = None,
    rotation=None,
    state_dim: Optional[int] = None,
    name: Optional[str] = None,
    reachable_only: bool = True,
) -> PointwiseConstraint:
    """Frame ``frame`` (a frame or body name of the plant) at ``position`` (world, metres) and/or
    ``rotation`` (a pydrake RotationMatrix, a 3 x 3 matrix, or roll-pitch-yaw angles) at ``time``.

    ``state_dim``: the system's N (the embedded positions, and the velocities after them in torque
    mode); by default the embedded positions' alone (kinematic mode). ``reachable_only``: refuse a
    position beyond the chain's reach (:func:`check_reach`) before any solve.
    """
    from pydrake.math import RollPitchYaw, RotationMatrix
    from pydrake.multibody.tree import JacobianWrtVariable

    plant = model.plant
    if plant.HasFrameNamed(frame):
        F = plant.GetFrameByName(frame)
    elif plant.HasBodyNamed(frame):
        F = plant.GetBodyByName(frame).body_frame()
    else:
        raise ValueError(f"frame {frame!r} is neither a frame nor a body of {model.source!r}")
    if position is None and rotation is None:
        raise ValueError(f"frame {frame!r}: give a position, a rotation or both")
    if position is not None and reachable_only:
        check_reach(model, F, np.asarray(position, dtype=float).reshape(3))
    emb = model.embedding
    N = state_dim if state_dim is not None else emb.position_dim
    Nq = emb.position_dim
    p_target = None if position is None else np.asarray(position, dtype=float).reshape(3)
    q_conj = None
    if rotation is not None:
        if isinstance(rotation, RotationMatrix):
            R = rotation
        else:
            r = np.asarray(rotation, dtype=float)
            R = RotationMatrix(RollPitchYaw(r)) if r.shape == (3,) else RotationMatrix(r)
        q_t = R.ToQuaternion().wxyz()
        q_conj = np.array([q_t[0], -q_t[1], -q_t[2], -q_t[3]])
    ctx = plant.CreateDefaultContext()
    world = plant.world_frame()

    def evaluator(x: np.ndarray):
        x = np.asarray(x, dtype=float).reshape(-1)
        q = emb.positions(x[None, :Nq])[0]
        dq = emb.positions_jacobian(x[None, :Nq])[0]  # (nq, Nq)
        plant.SetPositions(ctx, q)
        rows, jacs = [], []
        if p_target is not None:
            X_WF = plant.CalcRelativeTransform(ctx, world, F)
            Jv = plant.CalcJacobianTranslationalVelocity(ctx, JacobianWrtVariable.kQDot, F, np.zeros(3), world, world)
            rows.append(X_WF.translation() - p_target)
            jacs.append(Jv @ dq)
        if q_conj is not None:
            q_wf = plant.CalcRelativeTransform(ctx, world, F).rotation().ToQuaternion().wxyz()
            Jw = plant.CalcJacobianAngularVelocity(ctx, JacobianWrtVariable.kQDot, F, world, world)
            P = _quat_product_left(q_conj)
            if (P @ q_wf)[0] < 0.0:  # the sign of the same rotation that is near the target: continuous there
                q_wf = -q_wf
            rows.append((P @ q_wf)[1:])
            dquat = 0.5 * _left_product_matrix(q_wf[None])[0] @ Jw  # (4, nq): d q_WF / d q
            jacs.append((P @ dquat)[1:] @ dq)
        J = np.zeros((sum(r.size for r in rows), N))
        J[:, :Nq] = np.vstack(jacs)
        return np.concatenate(rows), J

    kind = "pose" if p_target is not None and q_conj is not None else "position" if q_conj is None else "orientation"
    return PointwiseConstraint(time, evaluator=evaluator, name=name or f"{frame} {kind}")
