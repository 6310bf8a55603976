"""Build the validation diagram of a demo solution, print its report, and write the diagram's graph.

    python diagrams/validation_diagram.py [manipulator|spacecraft] [--seed S] [--dot PATH]

The diagram is the one `escp-drake demo` validates and draws: EmbeddedDynamics (continuous
state in R^N, control input held per interval) -> EmbeddedToPositions -> the robot's
MultibodyPlant as a SceneGraph source (MultibodyPositionToGeometryPose) -> SceneGraph, whose
signed-distance queries check the simulated trajectory. `--dot` writes its GraphViz text.
"""

from __future__ import annotations

import argparse

from escp_drake import solve
from escp_drake.sim.simulation import build_simulation_diagram
from escp_drake.robots.arm import arm_problem
from escp_drake.robots.spacecraft import spacecraft_problem
from escp_drake.sim.validation import validate


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("robot", nargs="?", default="manipulator", choices=["manipulator", "spacecraft"])
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--dot", help="write the diagram as GraphViz text to this file")
    args = ap.parse_args()
    problem, robot = (arm_problem if args.robot == "manipulator" else spacecraft_problem)(seed=args.seed)
    result = solve(problem)
    print(result.summary())
    print(validate(problem, result, robot).summary())
    if args.dot:
        sim = build_simulation_diagram(problem.system, robot)
        with open(args.dot, "w") as f:
            f.write(sim.diagram.GetGraphvizString())
        print(f"wrote {args.dot}")


if __name__ == "__main__":
    main()
