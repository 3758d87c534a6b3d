"""The paper's incremental MPC on the SGPI state-space model (docs/paper_notes.md section 6), in CasADi.

Decision variables are the input increments du(k..k+Nc-1); the input follows as
u(k+i) = u(k-1) + sum_{j<=i} du(k+j) and is held after Nc. From the estimate x_hat(k) the
SGPI model (sma_lab.model.StateSpaceModel.casadi().F, not a copy of it) predicts Np steps:

    min  sum_{i=1..Np} Q (y(k+i) - y_ref)^2 + sum_{i=0..Nc-1} R du(k+i)^2
    s.t. du_min <= du <= du_max,  u_min <= u <= u_max,  y_min <= y(k+i) <= y_max  (i = 2..Np)

(the output bounds soft by default: MPCSettings.soft_output).

The output bound starts at i = 2 because u(k) reaches the stiffness only two samples later
(u -> T(k+1) -> w(k+2)): y(k+1) is already decided, and constraining it could make the problem
infeasible for reasons no input can change.

Two solvers share this problem:

- MPC: the full NLP, built once with parameters (x_hat, u_prev, y_ref), solved by IPOPT
  warm-started from the previous solution shifted by one sample (single shooting, SX-expanded);
  a failed warm solve is retried once cold before the safe fallback.
- RTIMPC: a Gauss-Newton real-time iteration: one SQP step per sample, i.e. one QP (daqp,
  shipped with CasADi) on the model linearised along the shifted previous plan.

Both return an MPCStep with the input and solver statistics. A failed solve never stops a loop:
the controller returns the previous input clipped to the bounds and sets ``success=False``.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, replace

import numpy as np

from ..model import StateSpaceModel
from ..params import check_number


@dataclass(frozen=True)
class MPCSettings:
    """Horizons, weights and bounds of the MPC (units: u = I^2 [A^2], y [N/m]).

    Np: prediction horizon [samples] (paper: 15, i.e. 1.5 s at Ts = 0.1 s).
    Nc: control horizon [samples], 1 <= Nc <= Np (paper: 5).
    Q: weight on the squared tracking error [1/(N/m)^2] (the paper leaves it open; 1).
    R: weight on the squared increment [1/A^4]; 1 (with Q = 1) was the best of a small sweep on
       the paper-mode Table 5 run under noise (notebook 06); larger R smooths the input but
       slows the reaction to the process noise' random walk of the stiffness.
    u_min, u_max: input bounds [A^2]; [0, 1] is a 1 A supply that can only heat.
    du_min, du_max: increment bounds per sample [A^2]; must contain 0 so holding the input is
       always allowed (default +-0.5: the full range in 0.2 s).
    y_min, y_max: output bounds [N/m], enforced on the predicted y(k+2..k+Np); the defaults
       (60, 170) bracket the model's whole range (80.6-153 N/m) and act only as a safety net.
    soft_output: output bounds as soft constraints (default True): one slack sigma >= 0 widens
       both output bounds at an exact-penalty cost slack_weight (sigma + sigma^2). When the hard
       problem is feasible the optimum has sigma = 0 (the penalty exceeds any multiplier
       met here), so the bounds hold exactly; when a disturbance has already pushed the
       predicted output past a bound, the problem stays solvable and the violation is minimised
       instead of the solver failing and the input freezing. False: hard output bounds.
    slack_weight: exact-penalty weight [1/(N/m)] and [1/(N/m)^2] of the slack.
    max_iter, tol: IPOPT iteration limit and tolerance. Most steps take 3-10 iterations; a few
       next to an active output bound need more than 50 (the smoothed operators are nearly
       kinked at eps = 1e-3), hence 200.
    """

    Np: int = 15
    Nc: int = 5
    Q: float = 1.0
    R: float = 1.0
    u_min: float = 0.0
    u_max: float = 1.0
    du_min: float = -0.5
    du_max: float = 0.5
    y_min: float = 60.0
    y_max: float = 170.0
    soft_output: bool = True
    slack_weight: float = 1e4
    max_iter: int = 200
    tol: float = 1e-6

    def __post_init__(self):
        for name in ("Np", "Nc", "max_iter"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, (int, np.integer)) or v < 1:
                raise ValueError(f"MPCSettings.{name} must be an integer >= 1, got {v!r}")
        if self.Nc > self.Np:
            raise ValueError(f"MPCSettings.Nc must be <= Np, got Nc={self.Nc}, Np={self.Np}")
        if not isinstance(self.soft_output, bool):
            raise ValueError(f"MPCSettings.soft_output must be True or False, got {self.soft_output!r}")
        for name in ("Q", "R", "u_min", "u_max", "du_min", "du_max", "y_min", "y_max", "tol", "slack_weight"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, (int, float, np.floating, np.integer)) \
                    or math.isnan(v):
                raise ValueError(f"MPCSettings.{name} must be a number, got {v!r}")
        for name in ("Q", "R", "u_min", "u_max", "du_min", "du_max", "tol", "slack_weight"):
            if not math.isfinite(getattr(self, name)):
                raise ValueError(f"MPCSettings.{name} must be finite, got {getattr(self, name)!r}")
        if self.Q <= 0:
            raise ValueError(f"MPCSettings.Q must be > 0, got {self.Q!r}")
        if self.R < 0:
            raise ValueError(f"MPCSettings.R must be >= 0, got {self.R!r}")
        if self.slack_weight <= 0:
            raise ValueError(f"MPCSettings.slack_weight must be > 0, got {self.slack_weight!r}")
        if self.tol <= 0:
            raise ValueError(f"MPCSettings.tol must be > 0, got {self.tol!r}")
        if self.u_min >= self.u_max:
            raise ValueError(f"MPCSettings: u_min ({self.u_min}) must be < u_max ({self.u_max})")
        if not self.du_min <= 0.0 <= self.du_max or self.du_min == self.du_max:
            raise ValueError(f"MPCSettings: need du_min <= 0 <= du_max with du_min < du_max, "
                             f"got du_min={self.du_min}, du_max={self.du_max}")
        if self.y_min >= self.y_max:
            raise ValueError(f"MPCSettings: y_min ({self.y_min}) must be < y_max ({self.y_max})")

    def with_(self, **changes) -> MPCSettings:
        """A validated copy with some fields changed."""
        return replace(self, **changes)


@dataclass
class MPCStep:
    """One controller call: the input u [A^2] to apply now and what the solver did.

    du: the planned increments (Nc,); u_plan: planned inputs (Np,); y_plan: predicted outputs
    y(k+1..k+Np) [N/m]; success: solver converged (else u is the safe fallback);
    iterations: IPOPT iterations (RTI: 1, its single SQP step); solve_time_s: wall time of the
    solver call; slack: the output-bound slack sigma [N/m] (0 when the bounds hold as planned).
    """

    u: float
    du: np.ndarray
    u_plan: np.ndarray
    y_plan: np.ndarray
    success: bool
    iterations: int
    solve_time_s: float
    status: str
    slack: float = 0.0


class MPCProblem:
    """The symbolic prediction shared by both solvers.

    Decision vector z = [du (Nc), sigma (1, only with soft output bounds)]; parameters
    p = [x_hat (nx), u_prev, y_ref]. Constraints g = [u(k..k+Nc-1), y(k+2..k+Np) - sigma,
    y(k+2..k+Np) + sigma] with bounds [u_min, u_max], (-inf, y_max], [y_min, inf).
    """

    def __init__(self, model: StateSpaceModel, s: MPCSettings):
        import casadi as ca

        cm = model.casadi()
        nx, Nc = model.nx, s.Nc
        nz = Nc + (1 if s.soft_output else 0)
        z = ca.SX.sym("z", nz)
        du = z[:Nc]
        sigma = z[Nc] if s.soft_output else ca.SX(0)
        p = ca.SX.sym("p", nx + 2)
        x, u_prev, y_ref = p[:nx], p[nx], p[nx + 1]
        p_w = ca.DM(model.p)
        u_cum = u_prev + ca.cumsum(du)
        us, ys = [], []
        for i in range(s.Np):
            ui = u_cum[min(i, Nc - 1)]
            x = cm.F(x, ui)
            us.append(ui)
            ys.append(ca.dot(p_w, x[1:]))
        u_plan, y_plan = ca.vertcat(*us), ca.vertcat(*ys)
        # residuals of the least-squares part of the cost (||res||^2), then the exact penalty
        res = [math.sqrt(s.Q) * (y_plan - y_ref), math.sqrt(s.R) * du]
        if s.soft_output:
            res.append(math.sqrt(s.slack_weight) * sigma)
        res = ca.vertcat(*res)
        y_ctl = y_plan[1:]  # y(k+1) is already decided: u(k) acts from y(k+2) on
        n_y = s.Np - 1
        self.ca, self.Nc, self.nz = ca, Nc, nz
        self.z, self.p, self.res = z, p, res
        self.lin_cost = s.slack_weight * sigma if s.soft_output else ca.SX(0)
        self.cost = ca.sumsqr(res) + self.lin_cost
        self.g = ca.vertcat(u_cum, y_ctl - sigma, y_ctl + sigma)
        self.lbg = np.r_[np.full(Nc, s.u_min), np.full(n_y, -np.inf), np.full(n_y, s.y_min)]
        self.ubg = np.r_[np.full(Nc, s.u_max), np.full(n_y, s.y_max), np.full(n_y, np.inf)]
        self.lbx = np.r_[np.full(Nc, s.du_min), [0.0] * (nz - Nc)]
        self.ubx = np.r_[np.full(Nc, s.du_max), [np.inf] * (nz - Nc)]
        self.plan = ca.Function("plan", [z, p], [u_plan, y_plan])


class _Base:
    """Common bookkeeping: parameters, warm start, fallback and the plan of the last call."""

    name = "MPC"

    def __init__(self, model: StateSpaceModel, settings: MPCSettings | None = None):
        if not isinstance(model, StateSpaceModel):
            raise ValueError("MPC model must be a sma_lab.model.StateSpaceModel")
        self.model = model
        self.settings = MPCSettings() if settings is None else settings
        if not isinstance(self.settings, MPCSettings):
            raise ValueError("MPC settings must be an MPCSettings")
        self.problem = MPCProblem(model, self.settings)
        self.reset()

    def reset(self):
        """Forget the warm start (call between independent runs)."""
        self._z = np.zeros(self.problem.nz)
        self._lam_x = np.zeros(self.problem.nz)
        self._lam_g = np.zeros(self.problem.lbg.size)

    def _params(self, x_hat, u_prev, y_ref):
        x_hat = np.asarray(x_hat, dtype=float)
        if x_hat.shape != (self.model.nx,) or not np.all(np.isfinite(x_hat)):
            raise ValueError(f"x_hat must be a finite vector of shape ({self.model.nx},)")
        return np.r_[x_hat, check_number("u_prev", u_prev), check_number("y_ref", y_ref)]

    def _shifted(self):
        """The previous plan moved one sample ahead (last increment 0), slack reset to 0."""
        Nc = self.problem.Nc
        return np.r_[self._z[1:Nc], 0.0, np.zeros(self.problem.nz - Nc)]

    def _result(self, z, p, success, iterations, t, status) -> MPCStep:
        s = self.settings
        Nc = self.problem.Nc
        u_prev = p[self.model.nx]
        if success:
            # IPOPT relaxes bounds by ~1e-8; clip so the applied input meets them exactly
            u = float(np.clip(u_prev + np.clip(z[0], s.du_min, s.du_max), s.u_min, s.u_max))
        else:  # safe input: hold the previous one (clipped), start the next solve cold
            u = float(np.clip(u_prev, s.u_min, s.u_max))
            z = np.zeros(self.problem.nz)
            self.reset()
        u_plan, y_plan = self.problem.plan(z, p)
        slack = float(z[Nc]) if self.problem.nz > Nc else 0.0
        return MPCStep(u, np.asarray(z[:Nc], dtype=float), np.asarray(u_plan).ravel(),
                       np.asarray(y_plan).ravel(), bool(success), int(iterations), float(t), status,
                       max(slack, 0.0))

    def __call__(self, x_hat, u_prev, y_ref) -> MPCStep:
        return self.step(x_hat, u_prev, y_ref)


class MPC(_Base):
    """EKF-MPC's optimiser: the NLP solved by IPOPT, warm-started from the shifted solution.

    MPC(model, settings=MPCSettings()); step(x_hat, u_prev, y_ref) -> MPCStep.
    """

    name = "EKF-MPC"

    def __init__(self, model: StateSpaceModel, settings: MPCSettings | None = None):
        super().__init__(model, settings)
        self.solver = build_ipopt(self.problem, self.settings, warm=True)
        self._cold = build_ipopt(self.problem, self.settings, warm=False)

    def step(self, x_hat, u_prev, y_ref) -> MPCStep:
        """Solve for the input to apply now, given the estimate, the previous input and the reference."""
        p = self._params(x_hat, u_prev, y_ref)
        pb = self.problem
        t0 = time.perf_counter()
        sol = self.solver(x0=self._shifted(), p=p, lbx=pb.lbx, ubx=pb.ubx, lbg=pb.lbg, ubg=pb.ubg,
                          lam_x0=self._lam_x, lam_g0=self._lam_g)
        st = self.solver.stats()
        iters = st.get("iter_count", 0)
        if not st["success"]:
            # A warm start can stall when the reference jumps while the input sits on a bound;
            # one cold solve from du = 0 with IPOPT's default barrier start recovers it.
            sol = self._cold(x0=np.zeros(pb.nz), p=p, lbx=pb.lbx, ubx=pb.ubx, lbg=pb.lbg, ubg=pb.ubg)
            st = self._cold.stats()
            iters += st.get("iter_count", 0)
        t = time.perf_counter() - t0
        ok = bool(st["success"])
        z = np.asarray(sol["x"]).ravel()
        if ok:
            self._z = z
            self._lam_x = np.asarray(sol["lam_x"]).ravel()
            self._lam_g = np.asarray(sol["lam_g"]).ravel()
        return self._result(z, p, ok, iters, t, st["return_status"])


def build_ipopt(problem: MPCProblem, s: MPCSettings, warm: bool = True):
    """The IPOPT solver of the MPC's NLP (built once; parameters enter at call time).

    warm=True: start from the given primal and dual point with a small barrier parameter (the
    shifted previous solution is close to the new optimum); warm=False: IPOPT's defaults.
    """
    ca = problem.ca
    nlp = {"x": problem.z, "p": problem.p, "f": problem.cost, "g": problem.g}
    ipopt = {"print_level": 0, "sb": "yes", "max_iter": s.max_iter, "tol": s.tol}
    if warm:
        ipopt.update({"warm_start_init_point": "yes", "warm_start_bound_push": 1e-6,
                      "warm_start_mult_bound_push": 1e-6, "mu_init": 1e-3, "mu_strategy": "adaptive"})
    opts = {"expand": True, "print_time": False, "error_on_fail": False, "ipopt": ipopt}
    return ca.nlpsol("mpc_warm" if warm else "mpc_cold", "ipopt", nlp, opts)


_QP_QUIET = {
    "daqp": {},
    "qrqp": {"print_iter": False, "print_header": False, "print_info": False},
    "osqp": {"osqp": {"verbose": False, "eps_abs": 1e-8, "eps_rel": 1e-8}},
    "qpoases": {"printLevel": "none"},
}


class RTIMPC(_Base):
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
                 qp_solver: str = "daqp"):
        if qp_solver not in self.QP_SOLVERS:
            raise ValueError(f"qp_solver must be one of {self.QP_SOLVERS}, got {qp_solver!r}")
        super().__init__(model, settings)
        ca = self.problem.ca
        pb = self.problem
        J = ca.jacobian(pb.res, pb.z)
        Jg = ca.jacobian(pb.g, pb.z)
        H = 2 * ca.mtimes(J.T, J) + 1e-9 * ca.SX.eye(pb.nz)
        g = 2 * ca.mtimes(J.T, pb.res) + ca.gradient(pb.lin_cost, pb.z)
        # everything the QP needs in one compiled call: (H, g, A, g(z_bar))
        self._lin = ca.Function("rti_lin", [pb.z, pb.p], [ca.densify(H), ca.densify(g), ca.densify(Jg),
                                                          pb.g])
        qp_opts = {"error_on_fail": False, **_QP_QUIET[qp_solver]}
        nz = pb.nz
        self._qp = ca.conic("rti_qp", qp_solver, {"h": ca.Sparsity.dense(nz, nz),
                                                  "a": ca.Sparsity.dense(pb.lbg.size, nz)}, qp_opts)

    def step(self, x_hat, u_prev, y_ref) -> MPCStep:
        p = self._params(x_hat, u_prev, y_ref)
        pb = self.problem
        t0 = time.perf_counter()
        z_bar = self._shifted()
        H, g, A, g0 = self._lin(z_bar, p)
        g0 = np.asarray(g0).ravel()
        sol = self._qp(h=H, g=g, a=A, lba=pb.lbg - g0, uba=pb.ubg - g0,
                       lbx=pb.lbx - z_bar, ubx=pb.ubx - z_bar)
        t = time.perf_counter() - t0
        st = self._qp.stats()
        ok = bool(st["success"])
        z = z_bar + np.asarray(sol["x"]).ravel()
        if ok:
            self._z = z
        return self._result(z, p, ok, 1, t, st.get("return_status", ""))
