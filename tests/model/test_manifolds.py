"""Geometric helpers and goal rows, against their definitions."""

import numpy as np

from escp_drake import Ball, ControlSet, quaternion_rows, torus_rows
from escp_drake.model.manifolds import (
    quat_angle_between,
    quat_conjugate,
    quat_from_axis_angle,
    quat_multiply,
    quat_omega,
    quat_slerp,
    torus_angles,
    torus_embed,
    torus_residual,
)


def test_quaternion_rows_are_the_vector_part_of_the_error_quaternion():
    rng = np.random.default_rng(0)
    g = quat_from_axis_angle(rng.standard_normal(3), 1.3)
    C, d = quaternion_rows(g, 7, offset=0)
    for _ in range(5):
        q = rng.standard_normal(4)
        x = np.concatenate([q, rng.standard_normal(3)])
        assert np.allclose(C @ x - d, quat_multiply(quat_conjugate(g), q)[1:])
    assert np.allclose(C[:, :4] @ g, 0) and np.allclose(C[:, :4] @ -g, 0)  # both signs of the goal
    assert np.linalg.matrix_rank(C) == 3


def test_torus_rows_vanish_at_the_goal_and_are_full_rank():
    q = np.array([0.3, -2.0, 1.0])
    C, d = torus_rows(q, 6)
    assert np.allclose(C @ torus_embed(q) - d, 0)
    assert np.allclose(C @ torus_embed(q + 0.1) - d, np.sin(0.1))
    assert np.linalg.matrix_rank(C) == 3


def test_omega_is_the_quaternion_product_with_the_body_rate():
    rng = np.random.default_rng(1)
    q, w = rng.standard_normal(4), rng.standard_normal(3)
    assert np.allclose(quat_omega(w) @ q, quat_multiply(q, np.concatenate([[0.0], w])))
    assert np.allclose(quat_omega(w), -quat_omega(w).T)


def test_slerp_and_embeddings():
    q0 = np.array([1.0, 0, 0, 0])
    q1 = quat_from_axis_angle([0, 0, 1], 2.0)
    path = quat_slerp(q0, -q1, np.linspace(0, 1, 5))  # the sign of q1 does not matter
    assert np.allclose(np.linalg.norm(path, axis=1), 1.0)
    assert abs(quat_angle_between(path[2], q0) - 1.0) < 1e-12
    assert abs(quat_angle_between(path[-1], q1)) < 1e-7
    a = np.array([0.1, -3.0, 2.5])
    assert np.allclose(torus_angles(torus_embed(a)), a)
    assert np.allclose(torus_residual(torus_embed(a)), 0)


def test_control_set_violation():
    U = ControlSet(dim=3, lower=-1.0, upper=1.0, balls=[Ball((0, 1), 1.0)])
    assert U.violation(np.array([[0.5, 0.5, 0.9]])) == 0.0
    assert np.isclose(U.violation(np.array([[0.0, 0.0, 1.5]])), 0.5)
    assert np.isclose(U.violation(np.array([[0.8, 0.8, 0.0]])), np.hypot(0.8, 0.8) - 1.0)


def test_each_systems_unit_norm_groups_are_its_manifold_rows():
    """E(x) is exactly |x_g|^2 - 1 over the declared groups, for every built-in system that declares them."""
    from escp_drake.benchmark.instances import make_instance
    from escp_drake.systems import rigid_body_attitude, torus_kinematics
    from escp_drake.systems.unicycle import unicycle_system

    systems = [torus_kinematics(3), rigid_body_attitude(), unicycle_system()]
    systems += [make_instance(r, 0).problem.system for r in ("manipulator", "spacecraft", "pendulum")]
    rng = np.random.default_rng(0)
    for system in systems:
        assert system.unit_norm_groups is not None, system.name
        X = rng.normal(size=(5, system.state_dim))
        expected = np.stack([np.sum(X[:, list(g)] ** 2, axis=1) - 1.0 for g in system.unit_norm_groups], axis=1)
        E = np.asarray(system.manifold_residual(X)).reshape(5, -1)
        np.testing.assert_allclose(np.sort(E, axis=1), np.sort(expected, axis=1), atol=1e-12, err_msg=system.name)
