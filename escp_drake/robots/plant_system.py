"""Any MultibodyPlant as an embedded system: from a model file, a directives file, or a user's plant.

Two modes (``mode``):

- ``"kinematic"``: the controls are the generalized velocities v, x = x_q (the embedded
  positions, robots/plant_embedding.py) and x' = G(x) v; U is the box of the plant's velocity
  limits (or the bounds given).
- ``"torque"``: the state is x = (x_q, v), the controls the actuation u, and

      x_q' = G(x_q) v,    v' = a(q(x_q), v, u) = M(q)^-1 (B u + tau_g(q) - C(q, v) v),

  the plant's own forward dynamics (``CalcTimeDerivatives``), affine in u. dF/dx comes from Drake's
  AutoDiffXd plant, seeded in (q, v) and carried to x_q by dq/dx; dF/du = [0; M^-1 B] from the
  mass matrix. U is the box of the actuators' effort limits (or the bounds given: Drake's shipped
  models declare infinite limits).

- ``"wrench"``: the state as in torque mode, the controls u = (tau, f) the spatial force on one
  floating body B at its origin, expressed in the world frame (Drake's ``F_Bo_W``, as its
  ``applied_spatial_force`` port takes it): B u becomes J_B(q)' u, with J_B the body origin's
  spatial velocity Jacobian in v (``CalcJacobianSpatialVelocity``), so v' = M^-1 (J_B' u + tau_g -
  C v) and dF/du = [0; M^-1 J_B']. U is the box of the bounds given (a body has no declared limits).

All three are control-affine, as E-SCP needs, and the circles' and quaternions' norms are kept by the
discrete dynamics alone, so the plant's configuration manifold is never constrained.
"""

from __future__ import annotations

import os
from dataclasses import dataclass, field
from typing import Callable, Optional, Sequence

import numpy as np

from ..model.control_set import ControlSet
from ..model.system import EmbeddedSystem
from .collision import CollisionModel
from .plant_closed_form import ClosedFormDynamics
from .plant_embedding import PlantEmbedding

MODES = ("kinematic", "torque", "wrench")
SECOND_ORDER = ("torque", "wrench")  # the modes whose state carries the velocities


def drake_model(path: str) -> str:
    """The absolute path of a model that ships in Drake's wheel, e.g. "drake/examples/acrobot/Acrobot.urdf"."""
    from pydrake.common import FindResourceOrThrow

    return FindResourceOrThrow(path)


@dataclass
class PlantModel:
    """A finalized MultibodyPlant (continuous, ``time_step = 0``) with its SceneGraph in a diagram,
    its embedding and a collision model on the same diagram."""

    diagram: object
    plant: object
    scene_graph: object
    embedding: PlantEmbedding = field(init=False)
    collision: CollisionModel = field(init=False)
    source: str = "plant"
    loader: Optional[Callable] = None  # adds the same model (and scene) to another plant: add_to_plant
    filters: list = field(default_factory=list)  # (link, link) pairs excluded from collision (collision_filters.py)
    _dynamics: Optional["PlantDynamics"] = field(init=False, default=None, repr=False)
    _wrench_dynamics: dict = field(init=False, default_factory=dict, repr=False)

    def __post_init__(self) -> None:
        if self.plant.time_step() != 0.0:
            raise ValueError(
                f"plant.time_step = {self.plant.time_step()}: the planner needs a continuous plant (time_step = 0)"
            )
        self.embedding = PlantEmbedding(self.plant)
        self.collision = CollisionModel(self.diagram, self.plant, self.scene_graph)

    @property
    def dynamics(self) -> "PlantDynamics":
        if self._dynamics is None:
            self._dynamics = PlantDynamics(self.plant)
        return self._dynamics

    def wrench_dynamics(self, body: str) -> "PlantDynamics":
        """The dynamics driven by a spatial force on ``body`` (wrench mode), made once per body."""
        if body not in self._wrench_dynamics:
            self._wrench_dynamics[body] = PlantDynamics(self.plant, wrench_body=body)
        return self._wrench_dynamics[body]

    # the interface the simulation and display use (as ArmModel's)
    def positions(self, X: np.ndarray) -> np.ndarray:
        return self.embedding.positions(np.atleast_2d(X)[:, : self.embedding.position_dim])

    def add_to_plant(self, plant, scene_graph) -> None:
        """Load the same model and scene into another (unfinalised) plant: a display or validation diagram's."""
        if self.loader is None:
            raise ValueError(
                "this PlantModel was made from a user's plant, which cannot be copied into another diagram; "
                "load it with load_plant to draw it"
            )
        self.loader(plant)

    def after_finalize(self, plant, scene_graph) -> None:
        """The model's collision filters (``filters``) on a copy of it in another diagram."""
        from .collision_filters import apply_filters

        apply_filters(plant, scene_graph, self.filters)


def load_plant(
    model: str,
    package_paths: Optional[dict] = None,
    scene=None,
    weld_base: Optional[str] = None,
    srdf: Optional[str] = None,
    auto_filter: bool = False,
    margin: float = 0.02,
    gravity: Optional[Sequence[float]] = None,
) -> PlantModel:
    """A :class:`PlantModel` from a model file (URDF, SDFormat, MJCF as far as Drake reads it) or a
    model directives file (``.dmd.yaml``).

    Args:
        model: the file's path.
        package_paths: {package name: folder} for ``package://`` URIs.
        scene: an optional escp_drake scene (name, JSON path or Scene) whose boxes and spheres are
            added as anchored obstacles.
        weld_base: the name of a body to weld to the world at the origin (a model whose base would
            otherwise float).
        srdf: an SRDF file whose ``disable_collisions`` pairs become collision filters
            (robots/collision_filters.py).
        auto_filter: also filter the pairs of the plant's links that are closer than ``margin`` at
            95 % of the sampled configurations; ``PlantModel.filters`` lists every filtered pair.
        gravity: the gravity vector (m/s^2, world frame) instead of Drake's (0, 0, -9.81): (0, 0, 0)
            for a flyer in orbit; every copy of the model (validation, display) has the same.
    """
    if gravity is not None and (np.shape(gravity) != (3,) or not np.all(np.isfinite(gravity))):
        shown = np.asarray(gravity).tolist() if isinstance(gravity, np.ndarray) else gravity
        raise ValueError(f"gravity must be 3 finite numbers (m/s^2), got {shown!r}")
    from pydrake.multibody.parsing import LoadModelDirectives, Parser, ProcessModelDirectives
    from pydrake.multibody.plant import AddMultibodyPlantSceneGraph
    from pydrake.systems.framework import DiagramBuilder

    if not isinstance(model, (str, os.PathLike)) or not os.path.isfile(model):
        raise ValueError(f"model = {model!r} is not a file")
    for name, folder in (package_paths or {}).items():
        if not os.path.isdir(folder):
            raise ValueError(f"package path {name}={folder!r} is not a folder")
    model = str(model)
    source = model
    if not model.endswith((".dmd.yaml", ".dmd.yml")):
        from .meshes import convert_stl_meshes, has_stl_meshes

        if has_stl_meshes(model):
            # Drake 1.51 takes no STL: a copy on cached OBJ conversions, made once (robots/meshes.py)
            model = str(convert_stl_meshes(model, package_paths=package_paths))
    if scene is not None:
        from .scene import Scene, load_scene

        scene = scene if isinstance(scene, Scene) else load_scene(scene)

    def loader(plant) -> None:
        parser = Parser(plant)
        for name, folder in (package_paths or {}).items():
            parser.package_map().Add(name, os.path.abspath(folder))
        try:
            if model.endswith((".dmd.yaml", ".dmd.yml")):
                ProcessModelDirectives(LoadModelDirectives(model), plant, parser)
            else:
                parser.AddModels(model)
        except RuntimeError as exc:
            how = (
                "; Drake 1.51 takes collision meshes as OBJ, VTK or glTF: convert the STL files with "
                "escp_drake.robots.meshes.convert_stl_meshes(model), which writes a copy of the model "
                "pointing at OBJ files"
                if ".stl" in str(exc).lower()
                else ""
            )
            raise ValueError(f"model {model!r}: Drake's parser refused it: {exc}{how}") from None
        if weld_base is not None:
            if not plant.HasBodyNamed(weld_base):
                raise ValueError(f"weld_base = {weld_base!r} is not a body of {model!r}")
            plant.WeldFrames(plant.world_frame(), plant.GetBodyByName(weld_base).body_frame())
        if gravity is not None:
            plant.mutable_gravity_field().set_gravity_vector(np.asarray(gravity, dtype=float))
        if scene is not None and plant.geometry_source_is_registered():
            # as Drake's parser does: a plant without a SceneGraph (a dynamics-only copy) gets no geometry
            from .scene import add_scene_geometry

            add_scene_geometry(plant, scene)

    from .collision_filters import always_close_pairs, apply_filters, srdf_pairs

    pairs = srdf_pairs(srdf) if srdf is not None else []
    if auto_filter and not (np.isfinite(margin) and margin > 0):
        raise ValueError(f"auto_filter needs a margin > 0, got {margin!r}")
    builder = DiagramBuilder()
    plant, scene_graph = AddMultibodyPlantSceneGraph(builder, 0.0)
    loader(plant)
    plant.Finalize()
    apply_filters(plant, scene_graph, pairs)
    diagram = builder.Build()
    if auto_filter:
        # sampled with the SRDF's pairs already filtered, so none of them is found again; declared on
        # the model's SceneGraph, like the SRDF's: the contexts made after see them
        found = always_close_pairs(diagram, plant, scene_graph, margin)
        apply_filters(plant, scene_graph, found)
        pairs = pairs + found
    return PlantModel(diagram, plant, scene_graph, source=source, loader=loader, filters=pairs)


class PlantDynamics:
    """The plant's forward dynamics a(q, v, u) = M(q)^-1 (B u + tau(q, v) - C(q, v) v) and its
    Jacobians, knot by knot (Drake has no batch over contexts).

    tau are the force elements' generalized forces (gravity, springs, joint damping), C(q, v) v the
    bias term; contact is not in it (obstacles are penalised rows), so the plant's SceneGraph query
    port is never needed. The Jacobians in (q, v) come from the AutoDiffXd plant's inverse
    dynamics (``_gradients``), and da/du = M^-1 B.
    """

    def __init__(self, plant, wrench_body: Optional[str] = None):
        from pydrake.autodiffutils import AutoDiffXd
        from pydrake.multibody.tree import MultibodyForces, MultibodyForces_

        self.plant = plant
        self.context = plant.CreateDefaultContext()
        self.forces = MultibodyForces(plant)
        self.ad_plant = plant.ToAutoDiffXd()
        self.ad_context = self.ad_plant.CreateDefaultContext()
        self.ad_forces = MultibodyForces_[AutoDiffXd](self.ad_plant)
        self.nq, self.nv = plant.num_positions(), plant.num_velocities()
        self.wrench_body = wrench_body
        if wrench_body is None:
            self.B = plant.MakeActuationMatrix()
            self.nu = plant.num_actuators()
        else:
            if not plant.HasBodyNamed(wrench_body):
                raise ValueError(f"wrench_body = {wrench_body!r}: the plant has no such body")
            body = plant.GetBodyByName(wrench_body)
            if not body.is_floating_base_body():
                raise ValueError(
                    f"wrench_body = {wrench_body!r} is not a floating body: a spatial force drives a free body"
                )
            self._frames = (body.body_frame(), plant.world_frame())
            ad_body = self.ad_plant.GetBodyByName(wrench_body)
            self._ad_frames = (ad_body.body_frame(), self.ad_plant.world_frame())
            self.B = None
            self.nu = 6
        self.use_closed_form = True  # False: the AutoDiffXd route even where a closed form exists
        self._closed: Optional[ClosedFormDynamics] = None
        self._closed_tried = False

    @property
    def closed_form(self) -> Optional[ClosedFormDynamics]:
        """The plant's dynamics in closed form (robots/plant_closed_form.py), built at the first use;
        None (the AutoDiffXd route) in wrench mode, where the plant cannot take it, or with
        ``use_closed_form`` off."""
        if not self.use_closed_form:
            return None
        if not self._closed_tried:
            self._closed_tried = True
            if self.B is not None:
                self._closed = ClosedFormDynamics.build(self.plant, self.B)
        return self._closed

    def input_map(self, plant=None, ctx=None):
        """The generalized forces per unit of u at the context's state (nv, nu): B, or J_B' (wrench mode)."""
        if self.B is not None:
            return self.B
        from pydrake.multibody.tree import JacobianWrtVariable

        plant, ctx = (self.plant, self.context) if plant is None else (plant, ctx)
        frames = self._frames if plant is self.plant else self._ad_frames
        J = plant.CalcJacobianSpatialVelocity(ctx, JacobianWrtVariable.kV, frames[0], np.zeros(3), frames[1], frames[1])
        return J.T

    def _rhs(self, plant, ctx, forces, u, G):
        """M a at the context's state under u, with G its input map there (``input_map``)."""
        plant.CalcForceElementsContribution(ctx, forces)
        return G @ u + plant.CalcGeneralizedForces(ctx, forces) - plant.CalcBiasTerm(ctx)

    def accelerations(self, Q: np.ndarray, V: np.ndarray, U: np.ndarray) -> np.ndarray:
        """a(q, v, u) (K, nv)."""
        if self.closed_form is not None:
            return self.closed_form.accelerations(Q, V, U)
        plant, ctx = self.plant, self.context
        out = np.empty((Q.shape[0], self.nv))
        for k in range(Q.shape[0]):
            plant.SetPositions(ctx, Q[k])
            plant.SetVelocities(ctx, V[k])
            out[k] = np.linalg.solve(
                plant.CalcMassMatrix(ctx), self._rhs(plant, ctx, self.forces, U[k], self.input_map())
            )
        return out

    def _gradients(self, q, v, u):
        """(a, da/dq, da/dv, M, G) at one state, G the input map there (da/du = M^-1 G). a from the
        double plant; its derivatives from the inverse dynamics ID(q, v, a) = M a + C v - tau,
        differentiated by the AutoDiffXd plant at the fixed a: ID(q, v, a(q, v)) = G u gives
        da/dz = -M^-1 dID/dz (one recursive pass in autodiff instead of the mass matrix's and the
        bias term's)."""
        from pydrake.autodiffutils import ExtractGradient, InitializeAutoDiff

        plant, ctx, nq = self.plant, self.context, self.nq
        plant.SetPositions(ctx, q)
        plant.SetVelocities(ctx, v)
        M = plant.CalcMassMatrix(ctx)
        G = self.input_map()  # once per state: in wrench mode it is the body's Jacobian
        a = np.linalg.solve(M, self._rhs(plant, ctx, self.forces, u, G))
        ad, actx = self.ad_plant, self.ad_context
        z = InitializeAutoDiff(np.concatenate([q, v]))[:, 0]
        ad.SetPositions(actx, z[:nq])
        ad.SetVelocities(actx, z[nq:])
        ad.CalcForceElementsContribution(actx, self.ad_forces)
        known = InitializeAutoDiff(a, np.zeros((a.size, z.size)))[:, 0]
        residual = ad.CalcInverseDynamics(actx, known, self.ad_forces)
        if self.B is None:  # ID(q, v, a) = J_B(q)' u: the input's generalized forces move with q
            residual = residual - self.input_map(ad, actx) @ np.asarray(u, dtype=float)
        da = -np.linalg.solve(M, ExtractGradient(residual))
        return a, da[:, :nq], da[:, nq:], M, G

    def jacobians(self, Q: np.ndarray, V: np.ndarray, U: np.ndarray):
        """(a (K, nv), da/dq (K, nv, nq), da/dv (K, nv, nv), da/du (K, nv, nu)): in closed form where
        the plant has one, else from the AutoDiffXd plant point by point."""
        if self.closed_form is not None:
            return self.closed_form.jacobians(Q, V, U)
        return self.autodiff_jacobians(Q, V, U)

    def autodiff_jacobians(self, Q: np.ndarray, V: np.ndarray, U: np.ndarray):
        """``jacobians`` from the AutoDiffXd plant's inverse dynamics, point by point."""
        K = Q.shape[0]
        a = np.empty((K, self.nv))
        dq, dv = np.empty((K, self.nv, self.nq)), np.empty((K, self.nv, self.nv))
        du = np.empty((K, self.nv, self.nu))
        for k in range(K):
            a[k], dq[k], dv[k], M, G = self._gradients(Q[k], V[k], U[k])
            du[k] = np.linalg.solve(M, G)
        return a, dq, dv, du

    def input_matrices(self, Q: np.ndarray) -> np.ndarray:
        """M(q)^-1 B (K, nv, nu)."""
        if self.closed_form is not None:
            return self.closed_form.input_matrices(Q)
        out = np.empty((Q.shape[0], self.nv, self.nu))
        for k in range(Q.shape[0]):
            self.plant.SetPositions(self.context, Q[k])
            out[k] = np.linalg.solve(self.plant.CalcMassMatrix(self.context), self.input_map())
        return out

    def accelerations_autodiff(self, q, v, u):
        """a(q, v, u) for AutoDiffXd arrays (any seeds): the chain rule through Drake's own
        derivatives in (q, v) and M^-1 B in u."""
        from pydrake.autodiffutils import ExtractGradient, ExtractValue, InitializeAutoDiff

        qv, uv = ExtractValue(q)[:, 0], ExtractValue(u)[:, 0]
        a, da_dq, da_dv, M, G = self._gradients(qv, ExtractValue(v)[:, 0], uv)
        gq, gv, gu = ExtractGradient(q), ExtractGradient(v), ExtractGradient(u)
        grad = da_dq @ gq + da_dv @ gv + np.linalg.solve(M, G) @ gu
        return InitializeAutoDiff(a, grad)[:, 0]


def _box(name: str, lower: np.ndarray, upper: np.ndarray, labels: Sequence[str]) -> ControlSet:
    for i, (lo, hi) in enumerate(zip(lower, upper)):
        if np.isfinite(lo) and np.isfinite(hi) and lo >= hi:
            raise ValueError(f"{name}[{i}] ({labels[i]}) = [{lo}, {hi}] is empty: a bound must be > 0")
        if not (np.isfinite(lo) and np.isfinite(hi)):
            raise ValueError(
                f"{name}[{i}] ({labels[i]}) = [{lo}, {hi}]: the plant declares no finite bound; give "
                f"{name} = (lower, upper) explicitly"
            )
    return ControlSet(dim=len(lower), lower=np.asarray(lower, float), upper=np.asarray(upper, float))


def resolve_bounds(given, default_lower, default_upper, n: int) -> tuple[np.ndarray, np.ndarray]:
    """(lower, upper) of n coordinates: ``given`` a scalar b (|.| <= b) or a pair (lower, upper),
    or None for the defaults."""
    if given is None:
        return np.asarray(default_lower, float), np.asarray(default_upper, float)
    if np.isscalar(given):
        b = float(given)
        return np.full(n, -b), np.full(n, b)
    lo, hi = (np.broadcast_to(np.asarray(g, float), (n,)).copy() for g in given)
    return lo, hi


def kinematic_system(model: PlantModel, velocity_bounds=None, name: Optional[str] = None) -> EmbeddedSystem:
    """x = x_q, u = v, x' = G(x) v (the module's docstring). ``velocity_bounds``: a scalar b (|v_i| <= b)
    or (lower, upper); by default the plant's velocity limits, which must then be finite.

    A chain of revolute joints with symmetric bounds is T^n, and gets the torus's system
    (systems/torus.py) with its closed-form Gauss step."""
    emb, plant = model.embedding, model.plant
    N, nv = emb.position_dim, emb.num_velocities
    lo, hi = resolve_bounds(velocity_bounds, plant.GetVelocityLowerLimits(), plant.GetVelocityUpperLimits(), nv)
    U = _box("velocity_bounds", lo, hi, velocity_names(model))
    name = name or f"{_stem(model)} (kinematic)"
    labels = dict(
        state_names=emb.coordinate_names(),
        control_names=velocity_names(model),
        state_groups=position_groups(model),
    )
    if emb.is_torus and np.array_equal(lo, -hi):
        from dataclasses import replace

        from ..systems.torus import torus_kinematics

        return replace(torus_kinematics(nv, hi, name=name), **labels)

    def dynamics(x, u):
        x2 = np.atleast_2d(x)
        return (emb.rate_matrix(x2)[0] @ u) if x2.dtype != object else _object_rate(emb, x, u)

    def batch_dynamics(X, V):
        return emb.rate(X, V)

    def batch_jacobian(X, V):
        return emb.rate_jacobian(V), emb.rate_matrix(X)

    return EmbeddedSystem(
        name,
        N,
        nv,
        dynamics,
        emb.manifold_residual,
        U,
        batch_dynamics=batch_dynamics,
        batch_jacobian=batch_jacobian,
        batch_input_matrix=emb.rate_matrix,
        unit_norm_groups=emb.unit_norm_groups(),
        **labels,
    )


WRENCH_NAMES = ("tau_x", "tau_y", "tau_z", "f_x", "f_y", "f_z")


def torque_system(model: PlantModel, effort_bounds=None, wrench_body: Optional[str] = None) -> EmbeddedSystem:
    """x = (x_q, v), u = actuation, x' = (G(x_q) v, a(q(x_q), v, u)) (the module's docstring).
    ``effort_bounds``: a scalar b (|u_i| <= b) or (lower, upper); by default the actuators' effort
    limits, which must then be finite. With ``wrench_body``, u is the spatial force (tau, f) on
    that floating body in the world frame (wrench mode), and ``effort_bounds`` must be given."""
    emb, plant = model.embedding, model.plant
    dyn = model.dynamics if wrench_body is None else model.wrench_dynamics(wrench_body)
    Nq, nv, nu = emb.position_dim, emb.num_velocities, dyn.nu
    if wrench_body is not None:
        if effort_bounds is None:
            raise ValueError(
                f"effort_bounds: wrench mode on {wrench_body!r} needs bounds on the torque and force (a scalar, "
                "or (lower, upper) of 6): a body declares none"
            )
        lo, hi = resolve_bounds(effort_bounds, np.full(6, -np.inf), np.full(6, np.inf), 6)
        U = _box("effort_bounds", lo, hi, list(WRENCH_NAMES))
    else:
        if nu == 0:
            raise ValueError(f"model {model.source!r} has no actuators: torque mode needs some")
        limits = np.array([_actuator(plant, i).effort_limit() for i in range(nu)])
        lo, hi = resolve_bounds(effort_bounds, -limits, limits, nu)
        U = _box("effort_bounds", lo, hi, actuator_names(model))
    N = Nq + nv

    def split(X):
        return X[:, :Nq], X[:, Nq:]

    def batch_dynamics(X, Uc):
        Xq, V = split(X)
        return np.concatenate([emb.rate(Xq, V), dyn.accelerations(emb.positions(Xq), V, Uc)], axis=1)

    def batch_jacobian(X, Uc):
        Xq, V = split(X)
        K = X.shape[0]
        _, da_dq, da_dv, da_du = dyn.jacobians(emb.positions(Xq), V, Uc)
        A = np.zeros((K, N, N))
        A[:, :Nq, :Nq] = emb.rate_jacobian(V)
        A[:, :Nq, Nq:] = emb.rate_matrix(Xq)
        A[:, Nq:, :Nq] = np.einsum("kaq,kqx->kax", da_dq, emb.positions_jacobian(Xq))
        A[:, Nq:, Nq:] = da_dv
        Bm = np.zeros((K, N, nu))
        Bm[:, Nq:] = da_du
        return A, Bm

    def batch_input_matrix(X):
        Bm = np.zeros((X.shape[0], N, nu))
        Bm[:, Nq:] = dyn.input_matrices(emb.positions(X[:, :Nq]))
        return Bm

    def dynamics(x, u):
        if np.asarray(x).dtype != object:
            return batch_dynamics(np.atleast_2d(x), np.atleast_2d(u))[0]
        xq, v = x[:Nq], x[Nq:]
        return np.concatenate([_object_rate(emb, xq, v), dyn.accelerations_autodiff(_object_positions(emb, xq), v, u)])

    return EmbeddedSystem(
        f"{_stem(model)} (torque)" if wrench_body is None else f"{_stem(model)} (wrench on {wrench_body})",
        N,
        nu,
        dynamics,
        lambda X: emb.manifold_residual(np.atleast_2d(X)[:, :Nq]),
        U,
        batch_dynamics=batch_dynamics,
        batch_jacobian=batch_jacobian,
        batch_input_matrix=batch_input_matrix,
        state_names=state_names(model, "torque"),
        control_names=actuator_names(model) if wrench_body is None else list(WRENCH_NAMES),
        state_groups={**position_groups(model), "velocities": list(range(Nq, N))},
        unit_norm_groups=emb.unit_norm_groups(),
    )


def _object_rate(emb: PlantEmbedding, x, v):
    """G(x) v for one state of AutoDiffXd entries (G is linear in x, so the float matrix's
    structure applies entry by entry)."""
    out = np.empty(emb.position_dim, dtype=object)
    for b in emb.blocks:
        s, j = b.x_start, b.v_start
        if b.kind == "revolute":
            out[s], out[s + 1] = -x[s + 1] * v[j], x[s] * v[j]
        elif b.kind == "prismatic":
            out[s] = v[j]
        elif b.kind == "planar":
            out[s], out[s + 1] = v[j], v[j + 1]
            out[s + 2], out[s + 3] = -x[s + 3] * v[j + 2], x[s + 2] * v[j + 2]
        else:  # quaternion floating: 1/2 (0, w) * quat, then p' = v_p
            qw, qx, qy, qz = x[s : s + 4]
            a, bb, c = v[j : j + 3]
            out[s : s + 4] = 0.5 * np.array(
                [
                    -a * qx - bb * qy - c * qz,
                    a * qw + bb * qz - c * qy,
                    bb * qw + c * qx - a * qz,
                    c * qw + a * qy - bb * qx,
                ],
                dtype=object,
            )
            out[s + 4 : s + 7] = v[j + 3 : j + 6]
    return out


def _object_positions(emb: PlantEmbedding, x):
    q = np.empty(emb.num_positions, dtype=object)
    for b in emb.blocks:
        s, i = b.x_start, b.q_start
        if b.kind == "revolute":
            q[i] = np.arctan2(x[s + 1], x[s])
        elif b.kind == "prismatic":
            q[i] = x[s]
        elif b.kind == "planar":
            q[i], q[i + 1], q[i + 2] = x[s], x[s + 1], np.arctan2(x[s + 3], x[s + 2])
        else:
            q[i : i + 7] = x[s : s + 7]
    return q


def _actuator(plant, i: int):
    from pydrake.multibody.tree import JointActuatorIndex

    return plant.get_joint_actuator(JointActuatorIndex(i))


def _stem(model: PlantModel) -> str:
    return os.path.splitext(os.path.basename(str(model.source)))[0]


def velocity_names(model: PlantModel) -> list[str]:
    """A label per generalized velocity, from the joints' names."""
    names = [""] * model.embedding.num_velocities
    for b in model.embedding.blocks:
        parts = {"revolute": [""], "prismatic": [""], "planar": ["vx", "vy", "w"]}.get(
            b.kind, ["wx", "wy", "wz", "vx", "vy", "vz"]
        )
        for i, p in enumerate(parts):
            names[b.v_start + i] = f"{p} {b.name}".strip() if p else f"v {b.name}"
    return names


def actuator_names(model: PlantModel) -> list[str]:
    return [_actuator(model.plant, i).name() for i in range(model.plant.num_actuators())]


def position_groups(model: PlantModel) -> dict:
    """{"joint positions": the circles' and sliders' coordinates, "attitude": quaternions, "position":
    floating and planar translations} over the embedded positions; empty groups left out."""
    groups: dict = {"joint positions": [], "attitude": [], "position": []}
    for b in model.embedding.blocks:
        idx = list(range(b.x_start, b.x_start + b.x_size))
        if b.kind == "quaternion_floating":
            groups["attitude"] += idx[:4]
            groups["position"] += idx[4:]
        elif b.kind == "planar":
            groups["position"] += idx[:2]
            groups["attitude"] += idx[2:]
        else:
            groups["joint positions"] += idx
    return {k: v for k, v in groups.items() if v}


def state_names(model: PlantModel, mode: str) -> list[str]:
    """A label per embedded state coordinate in ``mode``."""
    names = model.embedding.coordinate_names()
    return names + velocity_names(model) if mode == "torque" else names
