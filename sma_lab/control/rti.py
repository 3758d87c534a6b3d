"""Real-time-iteration MPC: one Gauss-Newton SQP step (one QP) per sample, on the problem of
sma_lab.control.mpc (same cost, constraints and bounds)."""

from __future__ import annotations

import time

from .._casadi_eval import NumericFunction
from .._signals import call_solver, deferred_signals
from ..models.statespace import StateSpaceModel
from ..plants.base import PlantLimits
from .mpc import MPCBase, MPCSettings, MPCStep

_QP_QUIET = {
    "daqp": {},
    "qrqp": {"print_iter": False, "print_header": False, "print_info": False},
    "osqp": {"osqp": {"verbose": False, "eps_abs": 1e-8, "eps_rel": 1e-8}},
    "qpoases": {"printLevel": "none"},
}


class RTIMPC(MPCBase):
    """Real-time-iteration MPC: one Gauss-Newton SQP step (one QP) per sample.

    Linearises the predicted outputs along the shifted previous plan du_bar,
    y(du) ~ y(du_bar) + J (du - du_bar), and solves the QP in d = du - du_bar:

        min 0.5 d' (2 J_r' J_r) d + (2 J_r' r)' d   s.t. linearised input and output bounds,

    r the residuals of the cost. The QP's Hessian is the Gauss-Newton one, positive definite
    when R > 0. Much cheaper than IPOPT; converges over consecutive samples instead of within one.

    qp_solver: a QP solver shipped with CasADi. The default "daqp" (dual active set) handles the
    degenerate active sets met here (input at 0 while cooling, output rows with zero
    sensitivity); "qrqp" is CasADi's own and fails on a few of those ("Failed to calculate
    search direction"), "osqp" works with a longer tail of solve times.
    """

    name = "RTI-MPC"
    QP_SOLVERS = ("daqp", "qrqp", "osqp", "qpoases")

    def __init__(self, model: StateSpaceModel, settings: MPCSettings | None = None,
                 limits: PlantLimits | None = None, qp_solver: str = "daqp"):
        if qp_solver not in self.QP_SOLVERS:
            raise ValueError(f"qp_solver must be one of {self.QP_SOLVERS}, got {qp_solver!r}")
        with deferred_signals():  # CasADi swallows a Ctrl-C met while it converts numpy (_signals)
            super().__init__(model, settings, limits)
            self._build(qp_solver)

    def _build(self, qp_solver: str) -> None:
        ca = self.problem.ca
        pb = self.problem
        J = ca.jacobian(pb.res, pb.z)
        Jg = ca.jacobian(pb.g, pb.z)
        H = 2 * ca.mtimes(J.T, J) + 1e-9 * ca.SX.eye(pb.nz)
        g = 2 * ca.mtimes(J.T, pb.res) + ca.gradient(pb.lin_cost, pb.z)
        # everything the QP needs in one compiled call: (H, g, A, g(z_bar))
        self._lin = NumericFunction(pb.machine(ca.Function("rti_lin", [pb.z, pb.p],
                                                           [ca.densify(H), ca.densify(g), ca.densify(Jg),
                                                            pb.g])))
        qp_opts = {"error_on_fail": False, **_QP_QUIET[qp_solver]}
        nz = pb.nz
        self._qp = NumericFunction(ca.conic("rti_qp", qp_solver, {"h": ca.Sparsity.dense(nz, nz),
                                                                  "a": ca.Sparsity.dense(pb.lbg.size, nz)},
                                            qp_opts))

    def solve(self, x_hat, u_prev, y_ref) -> MPCStep:
        """One real-time iteration from the shifted previous plan (arguments as MPC.solve).

        Parameters
        ----------
        x_hat : array_like
            State estimate (nx,).
        u_prev : float
            The input applied over the last sample [A^2].
        y_ref : float
            Stiffness reference [N/m].

        Returns
        -------
        MPCStep
            The input and the QP's statistics (iterations = 1).
        """
        p = self._params(x_hat, u_prev, y_ref)
        pb = self.problem
        t0 = time.perf_counter()
        z_bar, _ = pb.best_start(self._shifted(), p)
        H, g, A, g0 = self._lin(z_bar, p)
        g0 = g0.ravel()
        sol, st = call_solver(self._qp, h=H, g=g, a=A, lba=pb.lbg - g0, uba=pb.ubg - g0,
                              lbx=pb.lbx - z_bar, ubx=pb.ubx - z_bar)
        t = time.perf_counter() - t0
        ok = bool(st["success"])
        z = z_bar + sol["x"].ravel()
        if ok:
            self._z = z
        return self._result(z, p, ok, 1, t, st.get("return_status", ""))
