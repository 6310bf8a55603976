"""The KKT Newton method: semi-smooth Newton rounds on the KKT system, with chord steps, the
active set's corrections between rounds, and the acceptance of an answer (the package's docstring)."""

from __future__ import annotations

import time
from typing import Optional

import numpy as np
import scipy.sparse.linalg as spla

from ...model.cost import control_energy
from ...model.problem import Problem
from ...transcription import discretization
from ...transcription.duals import Duals
from .active_set import ActiveSet, is_between
from .kkt_system import KktSystem
from .parameters import NewtonParameters, NewtonReport


class KktNewton(KktSystem):
    """Newton's method on the KKT conditions of ``problem`` with the hinge weight ``omega``."""

    def _round(self, X, U, y, lam, active, report: NewtonReport):
        """Semi-smooth Newton iterations with the bounds and balls held; returns (converged, X, U, y, lam, msg)."""
        sigma = self._sigma(active)
        z = np.concatenate([X[1:].reshape(-1), U.reshape(-1)])
        ev = self._evaluate(X, U, active)
        F, dnu, dg = self._F(ev, y, lam, sigma)
        res = float(np.max(np.abs(F)))
        first = res
        if res > self.params.start_residual and not report.residuals:
            report.screened = True
            return False, X, U, y, lam, f"residual {res:.1e} at the iterate > start_residual"
        report.residuals.append(res)
        n, ne = self.n, y.size
        lu = None  # the round's last factorisation of J_F, for chord steps
        for it in range(self.params.max_iterations):
            if res <= self.params.tolerance:
                return True, X, U, y, lam, f"residual {res:.1e}"
            if lu is not None and res <= self.params.chord_residual:
                chord = self._chord_step(lu, z, y, lam, F, res, active, sigma)
                if chord is not None:
                    z, y, lam, X, U, ev, F, dnu, dg, res = chord
                    report.iterations += 1
                    report.chord_steps += 1
                    report.residuals.append(res)
                    continue
            H = self._hessian(X, U, y, lam, active, self._contact_hessians(X, active.candidates, lam, ev[5]))
            J = self._jacobian(ev, H, dnu, dg, sigma)
            try:
                lu = spla.splu(J)
                d = lu.solve(-F)
            except RuntimeError as exc:  # a singular Jacobian: dependent rows
                return False, X, U, y, lam, f"singular Newton matrix ({exc})"
            if not np.isfinite(d).all():
                return False, X, U, y, lam, "non-finite Newton step"
            dz, dy, dl = d[:n], d[n : n + ne], d[n + ne :]
            norm0 = float(F @ F)
            for alpha in (1.0, 0.5, 0.25, 0.125):
                Xn, Un = self.unpack(z + alpha * dz)
                try:
                    evn = self._evaluate(Xn, Un, active)
                except discretization.StageEquationsDiverged:  # a step too long for the Gauss stages
                    continue
                Fn, dnun, dgn = self._F(evn, y + alpha * dy, lam + alpha * dl, sigma)
                if np.isfinite(Fn).all() and float(Fn @ Fn) <= (1.0 - 1e-4 * alpha) * norm0:
                    break
            else:
                if res <= self.params.floor_tolerance:
                    return True, X, U, y, lam, f"residual {res:.1e}, at its rounding floor"
                return False, X, U, y, lam, f"no decrease of the residual ({res:.1e})"
            z, y, lam = z + alpha * dz, y + alpha * dy, lam + alpha * dl
            X, U, ev, F, dnu, dg = Xn, Un, evn, Fn, dnun, dgn
            res = float(np.max(np.abs(F)))
            report.iterations += 1
            report.residuals.append(res)
            hist = report.residuals
            if it >= 1 and res > 0.5 * hist[-3] and not self._patient:
                if res <= self.params.floor_tolerance:
                    return True, X, U, y, lam, f"residual {res:.1e}, at its rounding floor"
                # not halving over two iterations: outside Newton's fast basin, stop paying for it
                return False, X, U, y, lam, f"residual {first:.1e} -> {res:.1e} in {it + 1} iterations"
        if res <= self.params.floor_tolerance:
            return (
                True,
                X,
                U,
                y,
                lam,
                f"residual {res:.1e}" + ("" if res <= self.params.tolerance else ", at its rounding floor"),
            )
        return False, X, U, y, lam, f"residual {res:.1e} after {self.params.max_iterations} iterations"

    def _chord_step(self, lu, z, y, lam, F, res, active, sigma):
        """A full step with an earlier factorisation of J_F, kept only if it cuts the residual
        tenfold: near the solution, where J_F hardly changes, it converges about as fast as a
        Newton step at the price of one evaluation. None when it does not."""
        n, ne = self.n, y.size
        d = lu.solve(-F)
        if not np.isfinite(d).all():
            return None
        zn, yn, ln = z + d[:n], y + d[n : n + ne], lam + d[n + ne :]
        Xn, Un = self.unpack(zn)
        try:
            evn = self._evaluate(Xn, Un, active)
        except discretization.StageEquationsDiverged:
            return None
        Fn, dnun, dgn = self._F(evn, yn, ln, sigma)
        resn = float(np.max(np.abs(Fn)))
        if not np.isfinite(resn) or resn > 0.1 * res:
            return None
        return zn, yn, ln, Xn, Un, evn, Fn, dnun, dgn, resn

    def _corrections(self, X, U, y, lam, G, labels, active: ActiveSet, Gi=None, ilabels=None) -> tuple[ActiveSet, str]:
        """The corrected active set and what was wrong ('' at a KKT point; 'FAIL:...' when hopeless)."""
        _, _, y_box, y_ball = self._split(y, active)
        tol = 1e-9
        sigma = self._sigma(active)
        if lam.size and np.any(lam > sigma * (1.0 + 1e-6)):
            i = int(np.argmax(lam / sigma))
            return active, (
                f"FAIL:contact multiplier {lam[i]:.3g} > omega w_k = {sigma[i]:.3g} at knot "
                f"{active.candidates[i][0]} (the hinge prefers to penetrate)"
            )
        notes = []
        candidates = list(active.candidates)
        known = set(candidates)
        if G.size:
            ks, js = np.nonzero(G[1:] > tol)
            new = [
                (int(k) + 1, labels[k + 1][j])
                for k, j in zip(ks, js)
                if labels[k + 1][j] is not None and (int(k) + 1, labels[k + 1][j]) not in known
            ]
            if new:
                candidates += new
                notes.append(f"{len(new)} violated rows became candidates")
        if Gi is not None and Gi.size:
            ks, js = np.nonzero(Gi > tol)
            new = [
                (int(k), ilabels[k][j])
                for k, j in zip(ks, js)
                if ilabels[k][j] is not None and (int(k), ilabels[k][j]) not in known
            ]
            if new:
                candidates += new
                notes.append(f"{len(new)} violated rows between the knots became candidates")
        # bounds (c = u - bound): u = upper has y >= 0, u = lower has y <= 0; balls have y >= 0
        cs = self.p.system.control_set
        box = [(k, i, b) for (k, i, b), yb in zip(active.box, y_box) if (yb >= -tol if b == cs.upper[i] else yb <= tol)]
        if len(box) < len(active.box):
            notes.append(f"{len(active.box) - len(box)} bounds released")
        held = {(k, i) for k, i, _ in box}
        for bound, outside in ((cs.upper, U > cs.upper[None, :] + tol), (cs.lower, U < cs.lower[None, :] - tol)):
            for k, i in zip(*np.nonzero(outside)):
                if (int(k), int(i)) not in held:
                    box.append((int(k), int(i), float(bound[i])))
                    notes.append("a bound became active")
        balls = [kb for kb, yb in zip(active.balls, y_ball) if yb >= -tol]
        if len(balls) < len(active.balls):
            notes.append(f"{len(active.balls) - len(balls)} balls released")
        held_b = set(balls)
        for b, ball in enumerate(cs.balls):
            norms = np.linalg.norm(U[:, list(ball.indices)], axis=1)
            for k in np.nonzero(norms > ball.radius * (1.0 + tol))[0]:
                if (int(k), b) not in held_b:
                    balls.append((int(k), b))
                    notes.append("a ball became active")
        return ActiveSet(candidates, box, balls), "; ".join(notes)

    def run(
        self,
        X: np.ndarray,
        U: np.ndarray,
        duals: Optional[Duals],
        last_step: float,
        scp_cost: float,
        scp_iteration: int = 0,
        patient: bool = False,
    ) -> NewtonReport:
        """One attempt. ``patient``: a residual that does not halve over two iterations does not end
        the round (only ``max_iterations`` does): where the SCP's own tail contracts slowly, Newton's
        iterations are the cheaper ones even outside its fast basin."""
        self._patient = patient
        start = time.perf_counter()
        report = NewtonReport(False, "", scp_iteration)
        why = self.unsupported()
        if why:
            report.message = why
            return report
        X0, U0 = X, U
        active = self.initial_active_set(X, U, duals)
        y, lam = self.initial_multipliers(duals, active)
        for rnd in range(self.params.rounds):
            ok, X, U, y, lam, msg = self._round(X, U, y, lam, active, report)
            if not ok:
                report.message = f"round {rnd + 1}: {msg}"
                break
            G, _, labels = self._labelled_rows(X)
            Gi, ilabels = self._interval_labels(X)
            new_active, note = self._corrections(X, U, y, lam, G, labels, active, Gi, ilabels)
            if note.startswith("FAIL:"):
                report.message = note[5:]
                break
            if not note:
                report.message = msg
                report.success = True
                break
            y, lam = self._remap(y, lam, active, new_active)
            active = new_active
            report.message = f"active set still changing after {self.params.rounds} rounds ({note})"
        report.candidates = len(active.candidates)
        report.contacts = int(np.sum(lam > 0.0)) if lam.size else 0
        report.wall_time = time.perf_counter() - start
        if not report.success:
            return report
        distance = max(
            float(np.max(np.abs(X - X0))) / max(1.0, float(np.max(np.abs(X0)))),
            float(np.max(np.abs(U - U0))) / max(1.0, float(np.max(np.abs(U0)))),
        )
        report.cost = control_energy(self.h, U, self.R)
        if distance > self.params.max_distance * max(last_step, 1e-12):
            report.success = False
            report.message = (
                f"moved {distance:.2e} from the iterate, more than {self.params.max_distance:g} x "
                f"the last step {last_step:.2e}"
            )
            return report
        if report.cost > scp_cost * (1.0 + 1e-4) + 1e-12:
            report.success = False
            report.message = f"cost {report.cost:.8g} above the SCP iterate's {scp_cost:.8g}"
            return report
        report.states, report.controls = X, U
        report.duals = self._duals(X, U, y, lam, active, labels, ilabels)
        report.wall_time = time.perf_counter() - start
        return report

    def _duals(self, X, U, y, lam, active, labels, ilabels) -> Duals:
        """The KKT multipliers in the LEOCP's convention (Drake's dual of an equality row is -y)."""
        y_dyn, y_con, _, _ = self._split(y, active)
        lin = self.discrete.linearize_dynamics(X, U)
        initial = lin.jac_x0[0].T @ y_dyn[0]  # dJ*/dx0 = -(multiplier of x_0 - x0), from stationarity in x_0
        pen = np.zeros((self.K, int(sum(int(p.num_rows) for p in self.p.penalties))))
        ints = np.zeros((self.K - 1, self.intervals.num_rows))
        for (k, label), v in zip(active.candidates, lam):
            table, out = (ilabels, ints) if is_between(label) else (labels, pen)
            if label in table[k]:
                out[k, table[k].index(label)] = max(0.0, v)
        return Duals(-y_dyn.copy(), initial, [-c.copy() for c in y_con], pen, ints)


def kkt_newton(
    problem: Problem,
    X: np.ndarray,
    U: np.ndarray,
    duals: Optional[Duals],
    omega: float,
    params: Optional[NewtonParameters] = None,
    last_step: float = 1.0,
    scp_cost: float = np.inf,
    scp_iteration: int = 0,
    patient: bool = False,
) -> NewtonReport:
    """One attempt of the KKT Newton finish from the SCP iterate (X, U) and its LEOCP duals."""
    return KktNewton(problem, omega, params or NewtonParameters()).run(
        X, U, duals, last_step, scp_cost, scp_iteration, patient
    )
