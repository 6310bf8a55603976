"""The finish interface: a finish written outside the engine plugs in through EscpParameters.finishes."""

from dataclasses import dataclass, field, replace

import numpy as np

from escp_drake import Finish, FinishParameters, EscpParameters, Iterate, NewtonParameters, solve
from escp_drake.examples import attitude_slew
from escp_drake.finish.newton import kkt_newton


@dataclass
class Report:
    success: bool
    message: str
    states: np.ndarray = None
    controls: np.ndarray = None
    wall_time: float = 0.0
    counted: bool = True


class Refuses(Finish):
    """Attempts from every accepted iterate with a step below 0.1, and always fails."""

    name = "refuses"

    def __init__(self):
        self.seen = []

    def observe(self, iterate: Iterate) -> None:
        self.seen.append(iterate.iteration)

    def ready(self, iterate: Iterate) -> bool:
        return iterate.step <= 0.1

    def attempt(self, iterate: Iterate) -> Report:
        return Report(False, f"refused at {iterate.iteration}")


class NewtonByHand(Finish):
    """The KKT Newton attempt, called through the public function, from a step below 1e-2."""

    name = "by-hand"

    def ready(self, iterate: Iterate) -> bool:
        return iterate.step <= 1e-2 and not iterate.rows_violated and iterate.hard_dynamics

    def attempt(self, iterate: Iterate):
        return kkt_newton(
            iterate.problem, iterate.states, iterate.controls, iterate.duals(), iterate.omega, NewtonParameters()
        )


@dataclass
class Make(FinishParameters):
    kind: type
    made: list = field(default_factory=list)

    def create(self) -> Finish:
        self.made.append(self.kind())
        return self.made[-1]


def test_a_finish_of_ones_own_needs_no_change_to_the_engine():
    problem = attitude_slew(seed=0)
    base = EscpParameters(coarse_start=None)
    plain = solve(problem, replace(base, finishes=()))
    make = Make(Refuses)
    refused = solve(problem, replace(base, finishes=(make,)))
    # a finish that always fails changes nothing but the record of its attempts
    assert refused.finished_by == "scp" and refused.iterations == plain.iterations
    assert abs(refused.cost - plain.cost) <= 1e-12 * plain.cost
    assert refused.finishes and all(a.finish == "refuses" and not a.report.success for a in refused.finishes)
    assert [a.iteration for a in refused.finishes] == sorted(a.iteration for a in refused.finishes)
    # observed after every accepted iteration, once per solve
    assert len(make.made) == 1 and make.made[0].seen == [r.iteration for r in refused.history if r.accepted]
    assert "refuses" in refused.phase_times() and "failed refuses attempts" in refused.summary()
    # one that succeeds ends the solve with its trajectory, which is the problem's optimum
    by_hand = solve(problem, replace(base, finishes=(Make(Refuses), Make(NewtonByHand))))
    assert by_hand.converged and by_hand.finished_by == "by-hand"
    assert by_hand.iterations < plain.iterations
    assert abs(by_hand.cost - plain.cost) <= 1e-6 * plain.cost and by_hand.dynamics_error < 1e-12
    assert by_hand.finishes[-1].finish == "by-hand" and by_hand.finishes[-1].report.success
    assert by_hand.attempts("refuses") and by_hand.attempts("newton") == []
