"""The paper's two systems in their scenes: signed-distance gradients, generators, converged collision-free solves."""

import numpy as np
import pytest

from escp_drake import Status, solve
from escp_drake.model.manifolds import quat_angle_between, torus_angles, torus_embed, wrap_angle
from escp_drake.robots.scene import Scene, add_random_clutter, load_scene
from escp_drake.robots.arm import (
    angles_jacobian,
    arm_problem,
    build_arm,
    collision_penalty,
    sample_configuration,
    straight_line_collides,
)
from escp_drake.robots.spacecraft import build_flyer, flyer_positions, sample_position, spacecraft_problem

ARM_SEED = 1  # a default-scene instance whose straight line collides


@pytest.fixture(scope="module")
def arm():
    return build_arm("table_shelves")


@pytest.fixture(scope="module")
def flyer():
    return build_flyer("iss_module")


def _fd_check(model, q, cutoff, step=1e-6):
    """Each pair's d phi/dq against central differences of the same pair's distance."""
    dist, grad, names = model.signed_distances(q, cutoff)
    assert len(names) > 0
    checked = 0
    for i, pair in enumerate(names):
        fd = np.zeros(q.size)
        for j in range(q.size):
            vals = []
            for s in (1.0, -1.0):
                dq = np.zeros(q.size)
                dq[j] = s * step
                d2, _, n2 = model.signed_distances(q + dq, cutoff + 0.05, with_gradient=False)
                vals.append(d2[n2.index(pair)])
            fd[j] = (vals[0] - vals[1]) / (2 * step)
        assert np.allclose(grad[i], fd, atol=1e-6), (model.geometry_name(pair[0]), model.geometry_name(pair[1]))
        checked += 1
    return checked, names


def test_arm_signed_distance_gradients_match_finite_differences(arm):
    rng = np.random.default_rng(3)
    kinds = set()
    for _ in range(6):
        q = sample_configuration(arm, rng, clearance=-1.0)  # any configuration, penetrating ones included
        _, names = _fd_check(arm.collision, q, cutoff=0.25)
        for a, b in names:
            na, nb = arm.collision.geometry_name(a), arm.collision.geometry_name(b)
            kinds.add("self" if "panda" in na and "panda" in nb else "obstacle")
    assert kinds == {"self", "obstacle"}  # sphere-sphere (self and posts' sphere) and sphere-box pairs


def test_arm_penalty_chain_rule_in_the_embedding(arm):
    """d g / d x through q = atan2(y, x), against finite differences in R^14 (off the torus too)."""
    pen = collision_penalty(arm, num_rows=4)
    rng = np.random.default_rng(5)
    q = sample_configuration(arm, rng, clearance=-1.0)
    x = torus_embed(q) * rng.uniform(0.8, 1.2, 14)  # off the manifold: the chain rule must still hold
    G, J = pen.evaluate(x[None, :])
    eps = 1e-6
    for j in range(14):
        dx = np.zeros(14)
        dx[j] = eps
        Gp, _ = pen.evaluate((x + dx)[None, :])
        Gm, _ = pen.evaluate((x - dx)[None, :])
        active = G[0] > pen.margin - pen.cutoff
        assert np.allclose(((Gp - Gm) / (2 * eps))[0][active], J[0][active, j], atol=1e-6)
    # and dq/dx itself
    assert np.allclose(
        angles_jacobian(x[None, :])[0] @ (np.eye(14)[:, 0] * 1e-7) * 1e7,
        (torus_angles(x + np.eye(14)[0] * 1e-7) - torus_angles(x)) / 1e-7,
        atol=1e-5,
    )


def test_flyer_signed_distance_gradients_match_finite_differences(flyer):
    seen = set()
    for r in ([2.6, 0.4, 0.0], [1.9, -0.5, 0.5], [5.0, 3.0, -0.5], [5.5, 0.0, 0.8]):
        q = flyer_positions(np.array([r]))[0]
        _fd_check(flyer.collision, q, cutoff=0.5)
        _, _, names = flyer.collision.signed_distances(q, 0.5)
        seen |= {"sphere" if "sphere" in flyer.collision.geometry_name(b) else "box" for _, b in names}
    assert seen == {"sphere", "box"}


def test_generators_are_deterministic_and_collision_free(arm, flyer):
    p1, _ = arm_problem(seed=7, arm=arm)
    p2, _ = arm_problem(seed=7, arm=arm)
    assert np.array_equal(p1.instance.start, p2.instance.start) and np.array_equal(p1.instance.goal, p2.instance.goal)
    for q in (p1.instance.start, p1.instance.goal):
        assert arm.collision.min_distance(q) >= 0.02
        assert np.all(q >= arm.lower) and np.all(q <= arm.upper)
    assert straight_line_collides(arm, p1.instance.start, p1.instance.goal)
    s1, _ = spacecraft_problem(seed=3, flyer=flyer)
    s2, _ = spacecraft_problem(seed=3, flyer=flyer)
    assert np.array_equal(s1.x0, s2.x0) and np.array_equal(s1.instance.goal, s2.instance.goal)
    for r in (s1.x0[:3], s1.instance.goal[:3]):
        assert flyer.collision.min_distance(flyer_positions(r[None, :])[0]) >= 0.05
    c1 = add_random_clutter(arm.scene, 4, ([0.2, -0.6, 0.0], [0.8, 0.6, 0.9]), keep_clear=(np.zeros(3), 0.3))
    c2 = add_random_clutter(arm.scene, 4, ([0.2, -0.6, 0.0], [0.8, 0.6, 0.9]), keep_clear=(np.zeros(3), 0.3))
    assert c1.to_dict() == c2.to_dict() and len(c1.boxes) == len(arm.scene.boxes) + 3
    cluttered = build_arm(c1)
    q = sample_configuration(cluttered, np.random.default_rng(0), clearance=0.03)
    assert cluttered.collision.min_distance(q) >= 0.03
    iss = flyer.scene
    v1 = add_random_clutter(iss, 9, iss.keepin[0], num_boxes=2, num_spheres=2, size=(0.1, 0.25))
    assert (
        v1.to_dict()
        == add_random_clutter(iss, 9, iss.keepin[0], num_boxes=2, num_spheres=2, size=(0.1, 0.25)).to_dict()
    )
    assert (
        v1.to_dict()
        != add_random_clutter(iss, 10, iss.keepin[0], num_boxes=2, num_spheres=2, size=(0.1, 0.25)).to_dict()
    )
    variant = build_flyer(v1)
    r = sample_position(variant, np.random.default_rng(1), clearance=0.1)
    assert variant.collision.min_distance(flyer_positions(r[None, :])[0]) >= 0.1


def test_clear_errors_before_any_solve(arm, flyer):
    with pytest.raises(ValueError, match=r"scene 'no_such_room' is not a known scene name"):
        load_scene("no_such_room")
    with pytest.raises(ValueError, match=r"q0 = .* is (in collision: .* overlap by|not in collision, but within)"):
        arm_problem(q0=np.array([0.0, 0.0, 0.0, -1.5, 0.0, 1.5, 0.0]), arm=arm)
    with pytest.raises(ValueError, match=r"qf\[3\] = 0\.0000 rad is outside the joint limits"):
        arm_problem(qf=np.zeros(7), arm=arm)
    with pytest.raises(ValueError, match=r"rf = .* is in collision"):
        spacecraft_problem(r0=[0.5, 0.0, 0.0], rf=[2.6, 0.4, 0.5], flyer=flyer)
    with pytest.raises(ValueError, match=r"obstacle_spheres\[0\] must have a 3-vector center and radius > 0"):
        Scene.from_dict({"obstacle_spheres": [{"center": [0, 0, 0], "radius": -1}]})


def test_arm_instance_converges_collision_free(arm):
    problem, _ = arm_problem(seed=ARM_SEED, arm=arm, initialization="straight")
    pen = problem.penalties[0]
    assert pen.min_distance(problem.initial_guess[0]) < 0  # the straight line collides
    result = solve(problem)
    assert result.status is Status.CONVERGED, result.message
    assert pen.min_distance(result.states) >= 0.0
    # and on a grid 10x finer than the knots, in angles interpolated between knots
    Q = torus_angles(result.states)
    fine = np.concatenate(
        [Q[k] + np.linspace(0, 1, 10, endpoint=False)[:, None] * wrap_angle(Q[k + 1] - Q[k]) for k in range(len(Q) - 1)]
    )
    assert min(arm.collision.min_distance(q, cutoff=0.1) for q in fine) >= 0.0
    assert result.manifold_error <= 1e-8
    assert result.dynamics_error <= 1e-10
    assert np.max(np.abs(wrap_angle(Q[-1] - problem.instance.goal))) < 1e-8
    assert np.all(Q >= arm.lower - 1e-6) and np.all(Q <= arm.upper + 1e-6)


@pytest.mark.parametrize("scene, seed", [("iss_module", 1), ("iss_corner", 11)], ids=["iss_module", "iss_corner"])
def test_spacecraft_instance_converges_collision_free(scene, seed):
    problem, flyer = spacecraft_problem(scene=scene, seed=seed, initialization="straight")
    pen = problem.penalties[0]
    assert pen.min_distance(problem.initial_guess[0]) < 0
    result = solve(problem)
    assert result.status is Status.CONVERGED, result.message
    assert pen.min_distance(result.states) >= 0.0
    assert result.manifold_error <= 1e-8
    xf = result.states[-1]
    assert np.allclose(xf[:6], problem.instance.goal[:6], atol=1e-8)
    assert quat_angle_between(xf[6:10], problem.instance.goal[6:10]) < 1e-7
    assert np.max(np.abs(xf[10:13])) < 1e-8
    # thrust and torque within their balls
    assert np.max(np.linalg.norm(result.controls[:, :3], axis=1)) <= 0.7 + 1e-7


def test_keepin_route_goes_through_the_corridors_shared_face():
    flyer = build_flyer("iss_module")
    a, b = np.array([3.8, 0.5, 0.6]), np.array([5.5, 2.2, -0.5])  # corridor A to corridor B, round the corner
    route = flyer.scene.keepin_route(a, b)
    assert len(route) == 3 and np.allclose(route[[0, -1]], [a, b])
    assert np.allclose(route[1], [5.0, 1.0, 0.0])  # the centre of the face A and B share
    assert np.allclose(flyer.scene.keepin_route(a, [4.0, 0.5, 0.5]), [a, [4.0, 0.5, 0.5]])  # one corridor: the segment
    keepin, _ = spacecraft_problem(r0=a, rf=b, flyer=flyer)
    straight, _ = spacecraft_problem(r0=a, rf=b, flyer=flyer, initialization="straight")
    pen = keepin.penalties[0]
    assert pen.min_distance(straight.initial_guess[0]) < 0 <= pen.min_distance(keepin.initial_guess[0])
    with pytest.raises(ValueError, match="initialization"):
        spacecraft_problem(seed=0, flyer=flyer, initialization="rrt")


def test_roadmap_route_is_collision_free_and_deterministic():
    from escp_drake.robots.roadmap import polyline_at
    from escp_drake.robots.spacecraft import roadmap_route

    flyer = build_flyer("iss_module")
    problem, _ = spacecraft_problem(seed=1014, flyer=flyer, initialization="straight")
    a, b = problem.x0[:3], problem.instance.goal[:3]
    pen = problem.penalties[0]
    assert pen.min_distance(problem.initial_guess[0]) < 0  # the straight line runs through an obstacle box
    r1 = roadmap_route(flyer, a, b, 0.05, np.random.default_rng(3))
    r2 = roadmap_route(flyer, a, b, 0.05, np.random.default_rng(3))
    assert r1 is not None and np.array_equal(r1, r2)
    assert np.allclose(r1[0], a) and np.allclose(r1[-1], b)
    dense = polyline_at(r1, np.linspace(0.0, 1.0, 400))
    assert min(flyer.collision.min_distance(flyer_positions(p[None])[0]) for p in dense) >= 0.05 - 1e-3
    # the default initial guess follows such a route
    guess, _ = spacecraft_problem(seed=1014, flyer=flyer)
    assert pen.min_distance(guess.initial_guess[0]) >= 0.05 - 1e-3


def test_arm_roadmap_guess_is_collision_free_and_exact_in_the_dynamics(arm):
    from escp_drake.transcription import discretization

    problem, _ = arm_problem(seed=ARM_SEED, arm=arm)
    straight, _ = arm_problem(seed=ARM_SEED, arm=arm, initialization="straight")
    pen = problem.penalties[0]
    assert pen.min_distance(straight.initial_guess[0]) < 0 <= pen.min_distance(problem.initial_guess[0])
    X, U = problem.initial_guess
    r = discretization.residual(problem.system, problem.discretization, X, U, problem.steps)
    assert np.abs(r).max() < 1e-12
    with pytest.raises(ValueError, match="initialization"):
        arm_problem(seed=ARM_SEED, arm=arm, initialization="rrt")


def test_arm_pair_hessians_in_the_positions_match_differences_in_the_embedding(arm):
    """SignedDistancePenalty.pair_hessians (differences in the 7 angles, through q = atan2(y, x))
    against central differences in R^14 of the pair's gradient, off the torus too."""
    pen = collision_penalty(arm, num_rows=4)
    assert pen.positions_are_coordinates and pen.num_positions == 7
    rng = np.random.default_rng(8)
    states, pairs = [], []
    while len(states) < 4:
        q = sample_configuration(arm, rng, clearance=-1.0)
        x = torus_embed(q) * rng.uniform(0.9, 1.1, 14)
        _, _, labels = pen.evaluate_labelled(x[None, :])
        if labels[0][0] is not None:
            states.append(x)
            pairs.append(labels[0][0])
    X = np.array(states)
    H = pen.pair_hessians(X, pairs, 1e-6)
    ref = np.zeros_like(H)
    eps = 1e-5
    for j in range(14):
        dx = np.zeros(14)
        dx[j] = eps
        ref[:, :, j] = (pen.evaluate_pairs(X + dx, pairs)[1] - pen.evaluate_pairs(X - dx, pairs)[1]) / (2 * eps)
    ref = 0.5 * (ref + np.transpose(ref, (0, 2, 1)))
    assert np.abs(ref).max() > 1e-2  # curved: not trivially zero
    assert np.abs(H - ref).max() < 1e-4 * np.abs(ref).max()
    # the joints a pair's gradient does not read (pair_gradient_differences skips them) are
    # those its Hessian does not read either
    skipped = 0
    for i, (x, pair) in enumerate(zip(X, pairs)):
        grad_q = arm.collision.pair_distance(np.arctan2(x[1::2], x[0::2]), pair)[1]
        for j in np.flatnonzero(grad_q == 0.0):
            skipped += 1
            assert np.abs(ref[i][2 * j : 2 * j + 2]).max() < 1e-7
    assert skipped > 0


def test_signed_distance_rows_within_a_depth_are_those_of_the_full_evaluation(arm):
    """evaluate_within: every row whose value is at least -within[k] is the full evaluation's, in
    the same place with the same gradient; the others read as unused (value margin - cutoff)."""
    pen = collision_penalty(arm)
    rng = np.random.default_rng(12)
    X = np.array([torus_embed(sample_configuration(arm, rng, clearance=-1.0)) for _ in range(12)])
    G, J = pen.evaluate(X)
    within = rng.uniform(0.0, 0.08, X.shape[0])
    Gw, Jw = pen.evaluate_within(X, within)
    keep = G >= -within[:, None]
    assert keep.any() and (~keep & (G > pen.margin - pen.cutoff)).any()  # both kinds of rows occur
    assert np.array_equal(Gw[keep], G[keep]) and np.array_equal(Jw[keep], J[keep])
    assert np.all((Gw[~keep] == G[~keep]) | (Gw[~keep] == pen.margin - pen.cutoff))
    assert np.all(Jw[Gw == pen.margin - pen.cutoff] == 0.0)


def test_the_builders_describe_their_instance_in_a_typed_field():
    from escp_drake.model.instance import InstanceDescription
    from escp_drake.robots.arm import arm_problem
    from escp_drake.robots.unicycle import unicycle_scene_problem

    problem, arm = arm_problem(seed=4)
    d = problem.instance
    assert isinstance(d, InstanceDescription) and d.robot == "manipulator" and d.seed == 4
    assert d.scene == "table_shelves" and d.initialization == "roadmap"
    assert np.allclose(np.arctan2(problem.x0[1::2], problem.x0[0::2]), d.start)
    assert not hasattr(problem, "start_angles")  # nothing patched onto the Problem
    car, _ = unicycle_scene_problem(seed=2)
    assert car.instance.robot == "unicycle" and np.array_equal(car.instance.start, car.x0)
    with pytest.raises(ValueError, match="problem.instance"):
        type(car)(car.system, car.horizon, car.num_knots, car.x0, car.constraints, instance={"seed": 1})
