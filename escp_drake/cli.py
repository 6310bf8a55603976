"""``escp-drake``: the command line (``python -m escp_drake`` too)."""

from __future__ import annotations

import argparse
import sys

import numpy as np


def _demo(args: argparse.Namespace) -> int:
    from . import GustoParameters, solve
    from .examples import EXAMPLES

    if args.example not in EXAMPLES:
        print(f"unknown example {args.example!r}; choose one of {sorted(EXAMPLES)}", file=sys.stderr)
        return 2
    problem = EXAMPLES[args.example](seed=args.seed)
    params = GustoParameters(verbose=args.verbose, solver=args.solver)
    result = solve(problem, params)
    print(f"example           {args.example} ({problem.system.name}, N = {problem.system.state_dim}, "
          f"m = {problem.system.control_dim}, {problem.num_knots} knots, T = {problem.horizon:g} s, "
          f"{problem.discretization} rule)")
    print(result.summary())
    return 0 if result.converged else 1


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="escp-drake", description=__doc__)
    sub = parser.add_subparsers(dest="command", required=True)
    demo = sub.add_parser("demo", help="solve a built-in example and print a summary")
    demo.add_argument("example", nargs="?", default="torus", help="torus (default), attitude or double-integrator")
    demo.add_argument("--seed", type=int, default=0)
    demo.add_argument("--solver", default="clarabel")
    demo.add_argument("--verbose", "-v", action="store_true", help="one line per SCP iteration")
    args = parser.parse_args(argv)
    np.set_printoptions(precision=4)
    if args.command == "demo":
        return _demo(args)
    return 2


if __name__ == "__main__":
    sys.exit(main())
