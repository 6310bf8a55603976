"""The control set U's projection, which the rollouts use (scp/rollout.py)."""

import numpy as np

from escp_drake.model.control_set import Ball, ControlSet


def test_project_lands_in_the_set_and_keeps_what_is_in_it():
    cs = ControlSet(dim=4, lower=[-1, -1, -2, -2], upper=[1, 1, 2, 2], balls=[Ball((2, 3), 1.5)])
    U = np.array([[3.0, -0.5, 2.0, 2.0], [0.2, 0.3, 0.1, -0.1]])
    P = cs.project(U)
    assert cs.violation(P) <= 1e-12
    np.testing.assert_allclose(P[1], U[1])  # already inside: unchanged
    np.testing.assert_allclose(P[0, :2], [1.0, -0.5])
    np.testing.assert_allclose(np.linalg.norm(P[0, 2:]), 1.5)
