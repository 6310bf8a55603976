"""``escp-drake``: the command line (``python -m escp_drake`` too)."""

from __future__ import annotations

import argparse
import sys
import time

import numpy as np

SCENE_DEMOS = ("manipulator", "spacecraft")


def _build(example: str, seed: int, scene: str | None):
    """(problem, robot model or None) of a demo."""
    if example == "manipulator":
        from .systems.arm import arm_problem

        return arm_problem(scene=scene or "table_shelves", seed=seed)
    if example == "spacecraft":
        from .systems.spacecraft import spacecraft_problem

        return spacecraft_problem(scene=scene or "iss_module", seed=seed)
    from .examples import EXAMPLES

    return EXAMPLES[example](seed=seed), None


def _demo(args: argparse.Namespace) -> int:
    from . import GustoParameters, solve
    from .examples import EXAMPLES

    names = list(SCENE_DEMOS) + sorted(EXAMPLES)
    if args.example not in names:
        print(f"unknown example {args.example!r}; choose one of {names}", file=sys.stderr)
        return 2
    if args.scene is not None and args.example not in SCENE_DEMOS:
        print(f"--scene applies to {SCENE_DEMOS} only", file=sys.stderr)
        return 2
    if (args.meshcat or args.html) and args.example not in SCENE_DEMOS:
        print(f"--meshcat and --html apply to {SCENE_DEMOS} only", file=sys.stderr)
        return 2
    try:
        t0 = time.perf_counter()
        problem, robot = _build(args.example, args.seed, args.scene)
        t_build = time.perf_counter() - t0
        params = GustoParameters(verbose=args.verbose, solver=args.solver)
    except ValueError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    result = solve(problem, params)
    scene = f", scene {robot.scene.name}" if robot is not None else ""
    print(f"example           {args.example} ({problem.system.name}, N = {problem.system.state_dim}, "
          f"m = {problem.system.control_dim}, {problem.num_knots} knots, T = {problem.horizon:g} s, "
          f"{problem.discretization} rule{scene}, seed {args.seed})")
    print(result.summary())
    if robot is not None:
        collisions = problem.penalties[0]
        print(f"min signed dist   {collisions.min_distance(result.states):.4f} m at the knots "
              f"(straight-line guess: {collisions.min_distance(problem.initial_guess[0]):.4f} m)")
    print(f"solve time        {result.wall_time:.3f} s (building the problem: {t_build:.3f} s)")

    meshcat = None
    if args.meshcat or args.html:
        from .visualization import animate_in_meshcat

        meshcat, report = animate_in_meshcat(problem, result, robot)
    else:
        from .validation import validate

        report = validate(problem, result, robot)
    print(report.summary())
    if args.plots:
        from .visualization import write_plots

        for path in write_plots(result, args.plots, name=args.example):
            print(f"wrote             {path}")
    if args.html:
        from .visualization import write_static_html

        print(f"wrote             {write_static_html(meshcat, args.html)} (opens offline)")
    if args.meshcat:
        print(f"meshcat           {meshcat.web_url()}  (serving the animation; Ctrl-C to stop)", flush=True)
        try:
            while True:
                time.sleep(1.0)
        except KeyboardInterrupt:
            pass
    return 0 if result.converged and report.passed else 1


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="escp-drake", description=__doc__)
    sub = parser.add_subparsers(dest="command", required=True)
    demo = sub.add_parser("demo", help="solve a built-in problem and print a summary")
    demo.add_argument("example", nargs="?", default="manipulator",
                      help="manipulator (default), spacecraft, torus, attitude or double-integrator")
    demo.add_argument("--seed", type=int, default=1, help="instance seed (default 1)")
    demo.add_argument("--scene", default=None, help="scene name in models/scenes or path to a scene JSON file")
    demo.add_argument("--solver", default="clarabel")
    demo.add_argument("--verbose", "-v", action="store_true", help="one line per SCP iteration")
    demo.add_argument("--meshcat", action="store_true", help="show the animation in Meshcat and serve until Ctrl-C")
    demo.add_argument("--html", metavar="PATH", help="write the animation as one self-contained HTML page")
    demo.add_argument("--plots", metavar="DIR", help="write convergence.png and trajectory.png")
    args = parser.parse_args(argv)
    np.set_printoptions(precision=4)
    if args.command == "demo":
        return _demo(args)
    return 2


if __name__ == "__main__":
    sys.exit(main())
