"""Showing a solution: Meshcat animation (live or as one offline HTML page) and PNG plots."""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from ..scp.result import ScpResult


def scene_camera(scene, robot_points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """A camera pose (position, target) that frames the scene's geometry and the robot's path."""
    pts = [np.asarray(robot_points, dtype=float).reshape(-1, 3)]
    for lo, hi in scene.boxes if scene is not None else ():
        pts.append(np.vstack([lo, hi]))
    for c, r in scene.spheres if scene is not None else ():
        pts.append(np.vstack([c - r, c + r]))
    for o in scene.objects if scene is not None else ():
        pts.append(o.corners())
    allp = np.vstack(pts)
    # frame the robot's path with its surroundings, not the whole (possibly huge) station
    lo = np.percentile(allp, 5, axis=0)
    hi = np.percentile(allp, 95, axis=0)
    path = pts[0]
    lo, hi = np.minimum(lo, path.min(axis=0)), np.maximum(hi, path.max(axis=0))
    target = 0.5 * (lo + hi)
    size = float(np.linalg.norm(hi - lo))
    direction = np.array([1.0, -1.3, 0.9])
    return target + 0.95 * size * direction / np.linalg.norm(direction), target


def robot_points(robot, states: np.ndarray) -> np.ndarray:
    """Points the camera must see: for a plant model, its bodies along the path; for the arm, its
    base and reach; for the flyer, its path."""
    from ..robots.plant_system import PlantModel

    if isinstance(robot, PlantModel):
        return plant_body_points(robot, states)
    if states.shape[1] == 13:
        return states[:, 0:3]
    return np.array([[0.0, 0.0, 0.0], [0.0, 0.0, 1.1], [0.8, 0.0, 0.6], [-0.4, 0.0, 0.6]])


def plant_body_points(model, states: np.ndarray) -> np.ndarray:
    """The origins of the plant's bodies at every knot (K * bodies, 3)."""
    from pydrake.multibody.tree import BodyIndex

    plant, ctx = model.plant, model.collision.plant_context
    bodies = [plant.get_body(BodyIndex(i)) for i in range(plant.num_bodies())]
    pts = []
    for q in model.positions(states):
        plant.SetPositions(ctx, q)
        pts.extend(plant.EvalBodyPoseInWorld(ctx, b).translation() for b in bodies)
    return np.array(pts)


def animate_in_meshcat(problem, result: ScpResult, robot, meshcat=None, substeps: int = 4):
    """Replay the solution in the validation diagram with a MeshcatVisualizer recording it.

    Returns (meshcat, validation report); the recording is published, so the page animates.
    """
    from pydrake.geometry import Meshcat

    from .validation import validate

    meshcat = meshcat if meshcat is not None else Meshcat()
    camera, target = scene_camera(getattr(robot, "scene", None), robot_points(robot, result.states))
    meshcat.SetCameraPose(camera, target)
    report = validate(problem, result, robot, substeps=substeps, meshcat=meshcat, record=True)
    return meshcat, report


def write_static_html(meshcat, path: os.PathLike) -> Path:
    """One self-contained page (Meshcat.StaticHtml) that plays the recording offline."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(meshcat.StaticHtml())
    return path


def write_plots(result: ScpResult, directory: os.PathLike, name: str = "solution", system=None) -> list[Path]:
    """convergence.png (cost, Delta, omega, manifold error per iteration) and trajectory.png
    (controls with their bounds, and the states in the system's groups, named as the system names
    them: ``EmbeddedSystem.labels``)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    out = Path(directory)
    out.mkdir(parents=True, exist_ok=True)
    hist = result.history
    it = [r.iteration for r in hist]
    fig, axes = plt.subplots(2, 2, figsize=(10, 7))
    series = [
        ("cost (true, without penalty)", [r.cost for r in hist], False),
        ("trust region Delta", [r.delta for r in hist], True),
        ("penalty weight omega", [r.omega for r in hist], True),
        ("manifold error max|E(x)|", [max(r.manifold_error, 1e-17) for r in hist], True),
    ]
    for ax, (title, ys, log) in zip(axes.flat, series):
        acc = [r.accepted for r in hist]
        ax.plot(it, ys, "-", color="0.6", lw=1)
        ax.plot([i for i, a in zip(it, acc) if a], [y for y, a in zip(ys, acc) if a], "o", ms=3, label="accepted")
        ax.plot(
            [i for i, a in zip(it, acc) if not a], [y for y, a in zip(ys, acc) if not a], "x", ms=4, label="rejected"
        )
        if log:
            ax.set_yscale("log")
        ax.set_title(title)
        ax.set_xlabel("SCP iteration")
        ax.grid(alpha=0.3)
    axes.flat[0].legend()
    fig.suptitle(f"{name}: {result.status.value} after {result.iterations} iterations")
    fig.tight_layout()
    conv = out / "convergence.png"
    fig.savefig(conv, dpi=110)
    plt.close(fig)

    states, controls, groups = system.labels() if system is not None else (None, None, None)
    X, U, t = result.states, result.controls, result.times
    states = states or [f"x{j}" for j in range(X.shape[1])]
    controls = controls or [f"u{j}" for j in range(U.shape[1])]
    groups = groups or {"embedded state": list(range(X.shape[1]))}
    fig, axes = plt.subplots(1 + len(groups), 1, figsize=(10, 3.2 * (1 + len(groups))), sharex=True)
    a1 = axes[0]
    for j in range(U.shape[1]):
        line = a1.step(t[:-1], U[:, j], where="post", lw=1.2, label=controls[j])[0]
        if system is not None:  # the box's finite bounds, dashed in the control's colour
            for bound in (system.control_set.lower[j], system.control_set.upper[j]):
                if np.isfinite(bound):
                    a1.axhline(bound, ls="--", lw=0.8, color=line.get_color(), alpha=0.6)
    a1.set_ylabel("controls (held)")
    a1.legend(ncol=min(U.shape[1], 7), fontsize=7)
    a1.grid(alpha=0.3)
    for ax, (group, idx) in zip(axes[1:], groups.items()):
        for j in idx:
            ax.plot(t, X[:, j], lw=1, label=states[j])
        ax.set_ylabel(group)
        ax.legend(ncol=min(len(idx), 7), fontsize=7)
        ax.grid(alpha=0.3)
    axes[-1].set_xlabel("time (s)")
    fig.tight_layout()
    traj = out / "trajectory.png"
    fig.savefig(traj, dpi=110)
    plt.close(fig)
    return [conv, traj]
