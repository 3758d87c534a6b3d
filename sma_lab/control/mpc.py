"""The paper's incremental MPC on the SGPI state-space model (docs/paper_notes.md section 6), in CasADi.

Decision variables are the input increments du(k..k+Nc-1); the input follows as
u(k+i) = u(k-1) + sum_{j<=i} du(k+j) and is held after Nc. From the estimate x_hat(k) the
SGPI model (sma_lab.models.statespace.StateSpaceModel.casadi().F, not a copy of it) predicts Np steps:

    min  sum_{i=1..Np} Q (y(k+i) - y_ref)^2 + sum_{i=0..Nc-1} R du(k+i)^2
    s.t. du_min <= du <= du_max,  u_min <= u <= u_max,  y_min <= y(k+i) <= y_max  (i = 2..Np)

(the output bounds soft by default: MPCSettings.soft_output), plus two optional terms on the
plan's final, held input: the error of the steady output it leads to (MPCSettings.Q_terminal)
and the tracking error along the transient to it after the horizon (MPCSettings.tail_tau).

The output bound starts at i = 2 because u(k) reaches the stiffness only two samples later
(u -> T(k+1) -> w(k+2)): y(k+1) is already decided, and constraining it could make the problem
infeasible for reasons no input can change.

Two solvers share this problem, both with the verb ``solve(x_hat, u_prev, y_ref) -> MPCStep``:

- MPC (here): the full NLP, built once with parameters (x_hat, u_prev, y_ref), solved by IPOPT
  warm-started from the previous solution shifted by one sample (single shooting, SX-expanded);
  a failed warm solve is retried cold (from the candidate start plans, up to twice) before the
  safe fallback.
- RTIMPC (sma_lab.control.rti): a Gauss-Newton real-time iteration: one SQP step per sample, i.e.
  one QP (daqp, shipped with CasADi) on the model linearised along the shifted previous plan.

Both return an MPCStep with the input and solver statistics. A failed solve never stops a loop:
the optimiser returns the previous input clipped to the bounds and sets ``success=False``. An
interrupt does: every solver call goes through sma_lab._signals.call_solver, so a Ctrl-C or
SIGTERM that CasADi would catch (and report as a failed solve) is delivered when the call returns. They
plan from a state estimate; the measurement-driven controller that pairs one with an EKF is
sma_lab.control.ekf_mpc.EKFMPC.

Bounds come from the plant (sma_lab.plants.base.PlantLimits): settings left at None take the
input range [u_min, u_max] of the supply, increments of half that range per sample, and output
bounds a quarter of the identified output range beyond it (a safety net).
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, replace

import numpy as np

from .._casadi_eval import NumericFunction
from .._checks import check_choice, check_int, check_number
from .._signals import call_solver, deferred_signals
from ..models.statespace import StateSpaceModel
from ..plants.base import PlantLimits


@dataclass(frozen=True)
class MPCSettings:
    """Horizons, weights and bounds of the MPC (units: u = I^2 [A^2], y [N/m]).

    Parameters
    ----------
    Np : int
        Prediction horizon [samples], >= 2 (paper: 15, i.e. 1.5 s at Ts = 0.1 s): u(k) reaches the
        output from y(k+2) on, so Np = 1 would plan an input that changes nothing and is refused.
    Nc : int
        Control horizon [samples], 1 <= Nc <= Np (paper: 5).
    Q : float
        Weight on the squared tracking error: [1/(N/m)^2] with weights='raw' (the paper leaves it
        open; 1), [-] on ((y - y_ref)/y_span)^2 with weights='normalised'.
    R : float
        Weight on the squared increment: [1/A^4] with weights='raw' (1 with Q = 1 was the best of
        a small sweep on the paper-mode Table 5 run, the old default), [-] on (du/u_span)^2 with
        weights='normalised'. With raw weights and the paper's 72 N/m range, R = 1 is a
        penalty about 5000 times weaker than the tracking term for the same fraction of range,
        which lets the input chatter; the normalised weights carry across rigs.
    weights : str
        'raw' (default, the paper's cost as printed) or 'normalised': the cost becomes
        sum Q ((y - y_ref)/y_span)^2 + sum R (du/u_span)^2 (+ Q_terminal on the last error), so
        Q = R means that a move over the whole input range costs as much as an error of the
        whole output range for one sample (PlantLimits.u_span, y_span).
    y_span, u_span : float or None
        The scales of the normalised cost [N/m], [A^2]; None (default): the plant's identified
        output range and its input range (PlantLimits.y_span, u_span).
    Q_terminal : float
        Weight (same units as Q; default 0) on the error of the *steady* output the plan's
        final, held input leads to: for a model with ``casadi().y_ss`` (the augmented model of
        the offset-free EKF-MPC) the temperature's steady state at that input and one play
        step there (the operators remember only the extremes, so this is the stiffness after
        the transient); otherwise the last predicted output. Why: from a hold inside a
        hysteresis loop, a small input increase moves the stiffness only once the temperature
        has crossed the loop's dead zone, which can take longer than Np; without a terminal
        term the plan sees no gain, holds, and leaves a small steady error that a PI would
        integrate away. Its size is how many samples of that steady error the plan pays for: at
        the pipeline's 3 a 0.2 N/m error costs less than the move that removes it when that move
        must cross a dead zone, and the plan keeps it (paper mode, noise-free: 150.2 N/m held at
        150 with the spring 10 degC hotter than the PI's, so the next cooling step started late);
        at 300-3000, about the samples a Table 5 level lasts, it does not (noise-free, the EKF-MPC
        then comes within 0.07 N/m of the Oracle at 300, 0.01 at 3000). The tuning protocol tried
        both as structures until the steady-state target (target_weight) answered the same cause
        on every plant; its structures keep the pipeline's 3 (sma_lab.tuning_protocol.MPC_STRUCTURES;
        docs/control_scores.md, "The steady-state weight" and "A steady-state target").
    tail_tau : float
        Length of the cost's tail beyond the horizon [thermal time constants of the model,
        tau = Ts / (1 - a_c)] (default 0: no tail). The tracking error of the transient that the
        plan's final, held input leads to after the horizon, at TAIL_POINTS times spaced
        geometrically up to tail_tau x tau, each weighted Q x the samples it stands for, so the
        tail adds a quadrature of the same stage cost over that time (needs the augmented
        model's ``casadi().y_tail``: the temperature in closed form, one play step). Why: a
        spring far below its transformation band does not stiffen within Np for any input,
        so a horizon that short sees no gain in heating faster, and the steady-state term
        alone picks the held input that ends at the reference, reached as slowly as that
        input heats; the tail prices the time to get there.
    hold_weight : float
        Weight (same units as R; default 0: none) on the plan's final, held input differing
        from the input that holds the spring's temperature where the estimate has it now,
        u_hold = ((1 - a_c) T_hat - c_c - d_T) / b_c. Why: inside a hysteresis loop a whole
        interval of held inputs gives the same stiffness (the operators sit between their
        envelopes), so the tracking cost does not say which one to hold; the plan may hold an
        input that lets the temperature drift through the loop's dead zone until it meets a
        branch that the identified model places elsewhere than the plant has it, the stiffness
        moves, and the loop recovers by crossing the whole loop: a limit cycle. The term picks
        the input that keeps the temperature still. Where the spring sits in the dead zone is
        also a bet on the next step (a spring left to cool towards its cooling branch answers the
        next cooling step sooner). The tuning protocol tried it as structures per plant until
        the steady-state target (target_weight) answered the same cause; it is a setting and a
        sweep knob, not among sma_lab.tuning_protocol.MPC_STRUCTURES (docs/control_scores.md,
        "A hold term").
    target_weight : float
        Weight (same units as R; default 0: none) on the plan's final, held input differing from
        the steady-state target u_s: the held input whose steady stiffness (the model's y_ss from
        the estimate, its disturbance included) is nearest the reference, among equals the one
        target_rule picks (MPCProblem.steady_target). Needs the
        augmented model's ``casadi().y_ss``. Why: the move weight R prices each increment, the
        tracking cost a 1.5 s horizon; a small step that needs a large input change (from a
        cold spring below its transformation band, or across a dead zone) then costs more to
        make than its error costs to keep, and the plan keeps it: from a cold spring a 4 N/m step
        waited 80 s at the holding input (docs/control_scores.md, "A steady-state target"). The
        target is where the input must end; the term pulls the plan there (Muske and Badgwell
        2002, Pannocchia and Rawlings 2003: the regulator penalises the distance to the target
        that the disturbance estimate gives), and the target is one of the start plans.
    target_rule : str
        Which of the held inputs that give the reference's stiffness equally well is the target
        (used with target_weight > 0). Inside a hysteresis loop a whole interval does (from the
        input where the stiffness starts to fall on cooling to the one where it starts to rise
        on heating), and where the spring waits in it decides how soon it answers the next
        step: from the interval's cooling edge a cooling step moves the stiffness at once, a
        heating step must first cross the loop, and the other way round. 'range' (default): a
        prior over the next step, every reference of the range as likely: a level at fraction
        f of ref_range goes down next with probability f, so the target sits at fraction f of
        the interval from its heating edge towards its cooling edge (the top of the range waits
        at the cooling edge, the bottom at the heating edge, the middle in the middle), where those
        inputs meet the reference (within TARGET_MET, else as 'hold'). 'hold':
        the one nearest the input that holds the temperature where it is (the least move; the
        kit's rule before 'range': docs/control_scores.md, "Where the spring waits"). 'range'
        without a ref_range falls back to 'hold'.
    ref_range : tuple of float or None
        (y_lo, y_hi) [N/m], the references' range for target_rule 'range'; None (default): the
        plant's identified output range (PlantLimits.y_min, y_max), when it has one.
    move_l1 : float
        Weight (default 0: none) on the moves' absolute size, sum_i |du_i| / u_span (raw weights:
        sum_i |du_i| [1/A^2]), smoothed below MOVE_L1_SMOOTH of the input range so that the cost
        stays twice differentiable. Why: R prices du^2, so a small correction is nearly free and a
        large one dear; a linear price makes the plan keep its input unless a move pays for itself
        (a dead band where the cost is flat, as an early-stopped solver gives by accident, see tol)
        and leaves large moves cheaper than R does. It prices the input total variation that the
        comparison scores. The real-time iteration (sma_lab.control.rti) takes its gradient
        only: a Gauss-Newton Hessian has no curvature for it. A sweep knob, not a structure of the
        tuning protocol: on the tuning staircase it slowed the large steps' transients more than
        it gained (docs/control_scores.md, "A linear move price").
    input_weight : float
        Weight (same units as R; default 0: none) on the plan's final, held input above u_min,
        squared: the heating power the plan leaves on. Why: at a saturated level, or inside a
        hysteresis loop, many held inputs give the same stiffness, and the tracking cost lets the
        spring sit hotter than the level needs; a spring kept hot answers the next cooling step
        late (the cooling is passive). Among the inputs the tracking cannot tell apart, the term
        picks the least power. Not offset-free: wherever the model's stiffness barely answers the
        held input (a dead zone, placed by an identified model where the plant's is not) the term
        outweighs the tracking and the loop rests off the reference (the slow-sensor rig 1.4-2.6
        N/m below two levels at 1e-3), so it is no structure of the tuning protocol
        (docs/control_scores.md, "A power term").
    u_min, u_max : float or None
        Input bounds [A^2]; None (default): the plant's supply range (PlantLimits.u_min, u_max),
        [0, 1] for the paper's 1 A supply that can only heat.
    du_min, du_max : float or None
        Increment bounds per sample [A^2]; they must contain 0 so holding the input is always
        allowed; None (default): -+ half the input range (the full range in 0.2 s).
    y_min, y_max : float or None
        Output bounds [N/m], enforced on the predicted y(k+2..k+Np); None (default): a quarter
        of the identified output range beyond either end (for the paper's model, whose range
        pipeline.reference_range gives as 80.6-153.05 N/m, about 62-171 N/m), a safety net that
        the tracking never reaches; no bound when the plant's output range is unknown.
    soft_output : bool
        Output bounds as soft constraints (default True): one slack sigma >= 0 widens both
        output bounds at an exact-penalty cost slack_weight (sigma + sigma^2). When the hard
        problem is feasible the optimum has sigma = 0 (the penalty exceeds any multiplier met
        here), so the bounds hold exactly; when a disturbance has already pushed the predicted
        output past a bound, the problem stays solvable and the violation is minimised instead
        of the solver failing and the input freezing. False: hard output bounds.
    slack_weight : float
        Exact-penalty weight [1/(N/m)] and [1/(N/m)^2] of the slack.
    du_max_frac : float
        The default increment bound as a fraction of the input range, (0, 1] (default 0.5:
        the full range in two samples), used when du_min/du_max are None.
    start_candidates : bool
        Start each solve from the best of a few candidate plans (default True): the shifted
        previous plan, holding the input, and moving it as fast as the increment bounds allow to
        the top, the middle and the bottom of the input range; the candidate of lowest cost
        starts IPOPT (or is the RTI's linearisation point); small moves of 3 % and 10 % of the
        range either way are candidates too. Inside a hysteresis loop the
        stiffness does not move for small input changes (the operators sit between their
        envelopes), so at a reference step the cost's gradient at "hold" is near zero and a
        solver started there stays there for seconds; a candidate that crosses onto a branch
        sees the way out. Costs one evaluation of the cost per candidate (microseconds).
    max_iter : int
        IPOPT iteration limit. Most steps take 3-10 iterations; a few next to an active output
        bound need more than 50 (the smoothed operators are nearly kinked at eps = 1e-3), hence
        200.
    tol : float
        IPOPT's stopping tolerance [-] (on the cost as posed: with weights='normalised' the
        tracking term of a 1 N/m error is ~1e-4 per sample). Part of the controller, not only of
        its solver: at the default 1e-6 most warm-started solves on a rig stop after one
        iteration from the shifted plan, which keeps the input where the cost is flat (a dead
        zone, the noise); solved to the end (1e-9) the same weights chatter and hunt, and at
        1e-8 the tuning protocol picks other weights on every rig (docs/control_scores.md, "The
        solver's tolerance", "The protocol at tol 1e-8"). The stored tunings were made at 1e-6.
    compiled : bool
        Evaluate the NLP's functions (IPOPT's objective, constraints and derivatives; the RTI's
        linearisation; the plan and the start candidates' costs) as machine code compiled from
        CasADi's generated C (sma_lab._casadi_compile) instead of in CasADi's virtual machine
        (default False). The same numbers in ~40 % less time per IPOPT solve and ~55 % less per
        RTI step (docs/benchmarks.md); the first use of a problem on a machine compiles it (gcc
        -O1: ~30 s for the benchmark's NLP, ~1 min for a plant's EKF-MPC), later ones load the
        cached library. Needs a C compiler (``$CC``, else ``cc``).
    """

    Np: int = 15
    Nc: int = 5
    Q: float = 1.0
    R: float = 1.0
    weights: str = "raw"
    y_span: float | None = None
    u_span: float | None = None
    Q_terminal: float = 0.0
    tail_tau: float = 0.0
    hold_weight: float = 0.0
    target_weight: float = 0.0
    target_rule: str = "range"
    ref_range: tuple | None = None
    input_weight: float = 0.0
    move_l1: float = 0.0
    u_min: float | None = None
    u_max: float | None = None
    du_min: float | None = None
    du_max: float | None = None
    y_min: float | None = None
    y_max: float | None = None
    soft_output: bool = True
    slack_weight: float = 1e4
    start_candidates: bool = True
    du_max_frac: float = 0.5
    max_iter: int = 200
    tol: float = 1e-6
    compiled: bool = False

    BOUNDS = ("u_min", "u_max", "du_min", "du_max", "y_min", "y_max")
    WEIGHTS = ("raw", "normalised")
    TARGET_RULES = ("range", "hold")

    def __post_init__(self):
        for name in ("Nc", "max_iter"):
            object.__setattr__(self, name, check_int(f"MPCSettings.{name}", getattr(self, name), lo=1))
        object.__setattr__(self, "Np", check_int("MPCSettings.Np", self.Np))
        if self.Np < 2:  # y(k+1) is decided before u(k) acts: Np = 1 would leave nothing to control
            raise ValueError(f"MPCSettings.Np must be an integer >= 2 (u(k) reaches the output from y(k+2) "
                             f"on, so a horizon of 1 has nothing to control), got {self.Np!r}")
        if self.Nc > self.Np:
            raise ValueError(f"MPCSettings.Nc must be <= Np, got Nc={self.Nc}, Np={self.Np}")
        object.__setattr__(self, "du_max_frac", check_number("MPCSettings.du_max_frac", self.du_max_frac,
                                                             positive=True))
        if self.du_max_frac > 1:
            raise ValueError(f"MPCSettings.du_max_frac must be in (0, 1], got {self.du_max_frac!r}")
        if not isinstance(self.start_candidates, bool):
            raise ValueError(f"MPCSettings.start_candidates must be True or False, "
                             f"got {self.start_candidates!r}")
        if not isinstance(self.compiled, bool):
            raise ValueError(f"MPCSettings.compiled must be True or False, got {self.compiled!r}")
        if not isinstance(self.soft_output, bool):
            raise ValueError(f"MPCSettings.soft_output must be True or False, got {self.soft_output!r}")
        object.__setattr__(self, "Q", check_number("MPCSettings.Q", self.Q, positive=True))
        object.__setattr__(self, "R", check_number("MPCSettings.R", self.R, nonneg=True))
        check_choice("MPCSettings.weights", self.weights, self.WEIGHTS)
        check_choice("MPCSettings.target_rule", self.target_rule, self.TARGET_RULES)
        if self.ref_range is not None:
            r = self.ref_range
            if isinstance(r, (str, bytes)) or not hasattr(r, "__len__") or len(r) != 2:
                raise ValueError(f"MPCSettings.ref_range must be (y_lo, y_hi) [N/m], got {r!r}")
            lo, hi = (check_number("MPCSettings.ref_range", v) for v in r)
            if not lo < hi:
                raise ValueError(f"MPCSettings.ref_range must have y_lo < y_hi, got {r!r}")
            object.__setattr__(self, "ref_range", (lo, hi))
        object.__setattr__(self, "Q_terminal", check_number("MPCSettings.Q_terminal", self.Q_terminal,
                                                            nonneg=True))
        object.__setattr__(self, "tail_tau", check_number("MPCSettings.tail_tau", self.tail_tau,
                                                          nonneg=True))
        object.__setattr__(self, "hold_weight", check_number("MPCSettings.hold_weight", self.hold_weight,
                                                             nonneg=True))
        object.__setattr__(self, "input_weight", check_number("MPCSettings.input_weight", self.input_weight,
                                                              nonneg=True))
        object.__setattr__(self, "target_weight", check_number("MPCSettings.target_weight",
                                                               self.target_weight, nonneg=True))
        object.__setattr__(self, "move_l1", check_number("MPCSettings.move_l1", self.move_l1, nonneg=True))
        for name in ("y_span", "u_span"):
            if getattr(self, name) is not None:
                object.__setattr__(self, name, check_number(f"MPCSettings.{name}", getattr(self, name),
                                                            positive=True))
        for name in ("slack_weight", "tol"):
            v = check_number(f"MPCSettings.{name}", getattr(self, name), positive=True)
            object.__setattr__(self, name, v)
        for name in ("u_min", "u_max", "du_min", "du_max"):
            v = getattr(self, name)
            if v is not None:
                object.__setattr__(self, name, check_number(f"MPCSettings.{name}", v))
        for name in ("y_min", "y_max"):  # +-inf: no output bound
            v = getattr(self, name)
            if v is not None:
                if isinstance(v, bool) or not isinstance(v, (int, float, np.floating, np.integer)) \
                        or math.isnan(v):
                    raise ValueError(f"MPCSettings.{name} must be a number, got {v!r}")
                object.__setattr__(self, name, float(v))
        if self.u_min is not None and self.u_min < 0:
            raise ValueError(f"MPCSettings.u_min must be >= 0 (u = I^2), got {self.u_min!r}")
        if self.u_min is not None and self.u_max is not None and self.u_min >= self.u_max:
            raise ValueError(f"MPCSettings: u_min ({self.u_min}) must be < u_max ({self.u_max})")
        if self.du_min is not None and self.du_min > 0:
            raise ValueError(f"MPCSettings.du_min must be <= 0 (holding the input is always allowed), "
                             f"got {self.du_min!r}")
        if self.du_max is not None and self.du_max < 0:
            raise ValueError(f"MPCSettings.du_max must be >= 0 (holding the input is always allowed), "
                             f"got {self.du_max!r}")
        if self.du_min is not None and self.du_max is not None and self.du_min == self.du_max:
            raise ValueError("MPCSettings: need du_min < du_max")
        if self.y_min is not None and self.y_max is not None and self.y_min >= self.y_max:
            raise ValueError(f"MPCSettings: y_min ({self.y_min}) must be < y_max ({self.y_max})")

    def with_(self, **changes) -> MPCSettings:
        """A validated copy with some fields changed."""
        return replace(self, **changes)

    def resolved(self, limits: PlantLimits) -> MPCSettings:
        """A copy with every bound left at None taken from the plant's limits (class docstring).

        Parameters
        ----------
        limits : sma_lab.plants.base.PlantLimits
            The plant's input range [A^2] and, once identified, its output range [N/m].

        Returns
        -------
        MPCSettings
            Settings with all six bounds set.
        """
        if not isinstance(limits, PlantLimits):
            raise ValueError(f"limits must be a PlantLimits, got {type(limits).__name__}")
        span = limits.u_span
        if limits.y_min is not None:
            margin = 0.25 * limits.y_span
            y_lo, y_hi = limits.y_min - margin, limits.y_max + margin
        else:
            y_lo, y_hi = -math.inf, math.inf
        default = {"u_min": limits.u_min, "u_max": limits.u_max, "du_min": -self.du_max_frac * span,
                   "du_max": self.du_max_frac * span,
                   "y_min": y_lo, "y_max": y_hi}
        out = replace(self, **{k: default[k] for k in self.BOUNDS if getattr(self, k) is None})
        if out.u_span is None:
            out = replace(out, u_span=span)
        if out.y_span is None and limits.y_min is not None:
            out = replace(out, y_span=limits.y_span)
        if out.ref_range is None and limits.y_min is not None:
            out = replace(out, ref_range=(limits.y_min, limits.y_max))
        if out.weights == "normalised" and out.y_span is None:
            raise ValueError("MPCSettings: weights='normalised' needs y_span, or limits with the identified "
                             "output range (PlantLimits.with_output_range)")
        if out.u_max > limits.u_max + 1e-12 or out.u_min < limits.u_min - 1e-12:
            raise ValueError(f"MPCSettings: input bounds [{out.u_min:g}, {out.u_max:g}] A^2 exceed the "
                             f"plant's supply range [{limits.u_min:g}, {limits.u_max:g}] A^2")
        return out


TAIL_POINTS = 4  # the tail's quadrature points (MPCSettings.tail_tau)
TARGET_POINTS = 129  # inputs on which the steady-state target is sought (MPCProblem.steady_target)
TARGET_TOL = 0.02  # [N/m] steady stiffnesses within this of the nearest count as equal (steady_target)
# [N/m] the range rule places the target only among inputs that meet the reference within this (the
# steady error the kit's acceptance allows a rig); where none does (out of reach, or one grid step at a
# steep branch edge moves y_ss by more), the least move: a place chosen among equally wrong inputs
# jumped between the edge and the interval beside it with the noise, and the input with it
TARGET_MET = 0.3
# MPCSettings.move_l1's smoothing [fraction of the input range]: |v| is replaced by sqrt(v^2 + d^2) - d,
# quadratic below ~d (1e-3 A^2 on a 1 A supply, under the noise of a held input), linear above
MOVE_L1_SMOOTH = 1e-3


def tail_points(tail_tau: float, a_c: float, n: int = TAIL_POINTS) -> list:
    """The tail's quadrature: (m_j [samples after the horizon], weight_j [samples]) for j = 1..n.

    m_j = M^(j/n), M = tail_tau / (1 - a_c) (tail_tau thermal time constants), dense where the
    transient moves fast; weight_j = m_j - m_(j-1) (m_0 = 0), so the weights add up to M samples.

    Parameters
    ----------
    tail_tau : float
        The tail's length [thermal time constants] (> 0).
    a_c : float
        The thermal model's pole (0 < a_c < 1).
    n : int
        Points.

    Returns
    -------
    list of tuple
        [(m_j, weight_j), ...].
    """
    M = max(tail_tau / (1.0 - a_c), 1.0)
    ms = [M ** (j / n) for j in range(1, n + 1)]
    return [(m, m - (ms[j - 1] if j else 0.0)) for j, m in enumerate(ms)]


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


def holding_input(model: StateSpaceModel, x):
    """The input that keeps the spring's temperature where it is (MPCSettings.hold_weight).

    The thermal row T(k+1) = a_c T + b_c u + c_c (+ d_T, the augmented model's input disturbance)
    solved for T(k+1) = T(k).

    Parameters
    ----------
    model : StateSpaceModel
        The model (an AugmentedModel's input disturbance d_T is taken from x).
    x : array_like or casadi.SX
        The model's state (nx,): x[0] is the spring's temperature [degC].

    Returns
    -------
    float or casadi.SX
        u_hold = ((1 - a_c) x[0] - c_c - d_T) / b_c [A^2] (not clipped to the supply's range).
    """
    th = model.thermal
    i_dT = getattr(model, "i_dT", None)
    d_T = x[i_dT] if i_dT is not None else 0.0
    return ((1.0 - th.a_c) * x[0] - th.c_c - d_T) / th.b_c


class MPCProblem:
    """The symbolic prediction shared by both solvers.

    Decision vector z = [du (Nc), sigma (1, only with soft output bounds)]; parameters
    p = [x_hat (nx), u_prev, y_ref, u_target (steady_target; 0 when MPCSettings.target_weight is 0)].
    Constraints g = [u(k..k+Nc-1), y(k+2..k+Np) - sigma,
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
        p = ca.SX.sym("p", nx + 3)
        x, u_prev, y_ref, u_target = p[:nx], p[nx], p[nx + 1], p[nx + 2]
        y_of = getattr(cm, "y", None)
        if y_of is None:  # the plain 12-state model: its own output equation, z = H x = [T, y]
            def y_of(x):
                return cm.h(x)[1]
        u_cum = u_prev + ca.cumsum(du)
        us, ys = [], []
        for i in range(s.Np):
            ui = u_cum[min(i, Nc - 1)]
            x = cm.F(x, ui)
            us.append(ui)
            ys.append(y_of(x))
        u_plan, y_plan = ca.vertcat(*us), ca.vertcat(*ys)
        # residuals of the least-squares part of the cost (||res||^2), then the exact penalty
        if s.weights == "normalised":
            q, r_du = math.sqrt(s.Q) / s.y_span, math.sqrt(s.R) / s.u_span
            q_f, r_hold = math.sqrt(s.Q_terminal) / s.y_span, math.sqrt(s.hold_weight) / s.u_span
            r_in, r_tgt = math.sqrt(s.input_weight) / s.u_span, math.sqrt(s.target_weight) / s.u_span
        else:
            q, r_du, q_f = math.sqrt(s.Q), math.sqrt(s.R), math.sqrt(s.Q_terminal)
            r_hold, r_in = math.sqrt(s.hold_weight), math.sqrt(s.input_weight)
            r_tgt = math.sqrt(s.target_weight)
        res = [q * (y_plan - y_ref), r_du * du]
        if s.hold_weight > 0:
            res.append(r_hold * (u_cum[Nc - 1] - holding_input(model, p[:nx])))
        if s.input_weight > 0:
            res.append(r_in * (u_cum[Nc - 1] - s.u_min))
        self._y_ss_grid, self._model = None, model
        self._target_rule = "range" if s.target_rule == "range" and s.ref_range is not None else "hold"
        self._ref_range = s.ref_range
        self.has_target = s.target_weight > 0  # p's u_target is steady_target's (else 0, unused)
        if self.has_target:
            if getattr(cm, "y_ss", None) is None:
                raise ValueError("MPCSettings.target_weight > 0 needs a model with casadi().y_ss (the "
                                 "offset-free EKF-MPC's AugmentedModel)")
            res.append(r_tgt * (u_cum[Nc - 1] - u_target))
            self._u_grid = np.linspace(s.u_min, s.u_max, TARGET_POINTS)
            self._y_ss_grid = cm.y_ss.map(TARGET_POINTS)  # every grid input's steady stiffness in one call
        if s.Q_terminal > 0:
            y_ss = getattr(cm, "y_ss", None)
            y_end = y_ss(x, u_cum[Nc - 1]) if y_ss is not None else y_plan[-1]
            res.append(q_f * (y_end - y_ref))
        if s.tail_tau > 0:
            y_tail = getattr(cm, "y_tail", None)
            if y_tail is None:
                raise ValueError("MPCSettings.tail_tau > 0 needs a model with casadi().y_tail (the "
                                 "offset-free EKF-MPC's AugmentedModel)")
            for m, weight in tail_points(s.tail_tau, model.thermal.a_c):
                res.append(q * math.sqrt(weight) * (y_tail(x, u_cum[Nc - 1], m) - y_ref))
        if s.soft_output:
            res.append(math.sqrt(s.slack_weight) * sigma)
        res = ca.vertcat(*res)
        y_ctl = y_plan[1:]  # y(k+1) is already decided: u(k) acts from y(k+2) on
        n_y = s.Np - 1
        self.ca, self.Nc, self.nz = ca, Nc, nz
        self.z, self.p, self.res = z, p, res
        self.lin_cost = s.slack_weight * sigma if s.soft_output else ca.SX(0)
        if s.move_l1 > 0:  # |du| smoothed: sqrt(v^2 + d^2) - d, convex, 0 at v = 0
            v = du / s.u_span if s.weights == "normalised" else du
            d = MOVE_L1_SMOOTH if s.weights == "normalised" else MOVE_L1_SMOOTH * s.u_span
            self.lin_cost = self.lin_cost + s.move_l1 * ca.sum1(ca.sqrt(v * v + d * d) - d)
        self.cost = ca.sumsqr(res) + self.lin_cost
        self.g = ca.vertcat(u_cum, y_ctl - sigma, y_ctl + sigma)
        self.lbg = np.r_[np.full(Nc, s.u_min), np.full(n_y, -np.inf), np.full(n_y, s.y_min)]
        self.ubg = np.r_[np.full(Nc, s.u_max), np.full(n_y, s.y_max), np.full(n_y, np.inf)]
        self.lbx = np.r_[np.full(Nc, s.du_min), [0.0] * (nz - Nc)]
        self.ubx = np.r_[np.full(Nc, s.du_max), [np.inf] * (nz - Nc)]
        self.compiled = s.compiled
        self.plan = NumericFunction(self.machine(ca.Function("plan", [z, p], [u_plan, y_plan])))
        self.cost_fn = ca.Function("cost", [z, p], [self.cost])
        self.u_min, self.u_max, self.du_min, self.du_max = s.u_min, s.u_max, s.du_min, s.du_max
        self.start_candidates = s.start_candidates
        self._y_ss_fn = None
        self._cost_many = None

    def machine(self, fn):
        """fn as it is evaluated: compiled when MPCSettings.compiled, else as built."""
        if not self.compiled:
            return fn
        from .._casadi_compile import compiled_function

        return compiled_function(fn)

    def candidates(self, z_shift, u_prev: float, u_target: float | None = None) -> list:
        """Candidate start plans: the shifted one, hold, the fastest moves to the top, the
        middle and the bottom of the input range, small moves of 3 % and 10 % of the range
        either way (MPCSettings.start_candidates), and with a u_target [A^2] the fastest move to it."""
        out = [np.asarray(z_shift, dtype=float), np.zeros(self.nz)]
        span = self.u_max - self.u_min
        targets = [self.u_max, 0.5 * (self.u_min + self.u_max), self.u_min]
        targets += [u_prev + f * span for f in (-0.1, -0.03, 0.03, 0.1)]  # small moves: a dead zone's edge
        if u_target is not None:
            targets.append(u_target)
        lo, hi = self.du_min, self.du_max
        for target in targets:
            target = min(max(target, self.u_min), self.u_max)
            du, u = [0.0] * self.nz, float(u_prev)
            for i in range(self.Nc):
                step = min(max(target - u, lo), hi)  # plain floats: np.clip costs ~100x more here
                du[i], u = step, u + step
            out.append(np.array(du))
        return out

    def parameters(self, x_hat, u_prev: float, y_ref: float) -> np.ndarray:
        """The NLP's parameter vector p = [x_hat, u_prev, y_ref, u_target].

        Parameters
        ----------
        x_hat : numpy.ndarray
            The state estimate (nx,).
        u_prev : float
            The input applied last [A^2].
        y_ref : float
            The reference [N/m].

        Returns
        -------
        numpy.ndarray
            p (nx + 3,); u_target is steady_target's with a target weight, else 0 (unused).
        """
        u_target = self.steady_target(x_hat, y_ref) if self.has_target else 0.0
        # np.concatenate, not np.r_: np.r_ parses its index each call (~10 us a step here)
        return np.concatenate((x_hat, (u_prev, y_ref, u_target)))

    def steady_target(self, x_hat, y_ref: float) -> float:
        """The steady-state target u_s (MPCSettings.target_weight) [A^2].

        On TARGET_POINTS inputs spread over the supply's range, the steady stiffness each would
        lead to from x_hat (the model's y_ss: the temperature's steady state, one play step
        there, the disturbance estimate added); u_s is the one nearest y_ref, and among those
        within TARGET_TOL of the nearest (a whole interval of inputs holds a stiffness inside a
        hysteresis loop, or below the transformation band) the one MPCSettings.target_rule
        picks: with 'range' the one at fraction f = (y_ref - y_lo) / (y_hi - y_lo) of ref_range
        from the interval's highest input (heating edge) towards its lowest (cooling edge) when
        they meet the reference within TARGET_MET, otherwise and with 'hold' the one nearest the
        input that holds the temperature where it is (holding_input). A grid, not a root
        search: y_ss is flat over such intervals, where Newton's method has no slope to follow.

        Parameters
        ----------
        x_hat : numpy.ndarray
            The state estimate (nx,).
        y_ref : float
            The reference [N/m].

        Returns
        -------
        float
            u_s [A^2], within [u_min, u_max].

        Raises
        ------
        ValueError
            If the problem was built without a target weight.
        """
        if not self.has_target:  # the grid is built only with a target weight
            raise ValueError("steady_target needs MPCSettings.target_weight > 0")
        if self._y_ss_fn is None:
            self._y_ss_fn = NumericFunction(self.machine(self._y_ss_grid))
        x_hat = np.asarray(x_hat, dtype=float)
        ys = np.asarray(self._y_ss_fn(x_hat, self._u_grid), dtype=float).ravel()  # x_hat for every column
        err = np.abs(ys - y_ref)
        u_near = self._u_grid[err <= err.min() + TARGET_TOL]
        if self._target_rule == "range" and err.min() <= TARGET_MET:
            # heating raises the stiffness: the higher the level in its range, the likelier the next
            # step goes down, and the nearer the cooling edge (the lowest input) the spring waits
            lo, hi = self._ref_range
            f = min(max((float(y_ref) - lo) / (hi - lo), 0.0), 1.0)
            u_pref = u_near.max() - f * (u_near.max() - u_near.min())
        else:
            u_pref = float(holding_input(self._model, x_hat))
        return float(u_near[np.argmin(np.abs(u_near - u_pref))])

    def best_start(self, z_shift, p) -> tuple:
        """(z0, shifted): the candidate of lowest cost, and whether it is the shifted plan."""
        if not self.start_candidates:
            return np.asarray(z_shift, dtype=float), True
        cands = self.candidates(z_shift, float(p[-3]), float(p[-1]) if self.has_target else None)
        if self._cost_many is None:  # every candidate's cost in one compiled call
            self._cost_many = NumericFunction(self.machine(self.cost_fn.map(len(cands))))
        costs = self._cost_many(np.column_stack(cands), p).ravel()
        i = int(np.argmin(costs))
        # keep the shifted plan unless another is clearly better (ties: the warm start wins)
        if costs[i] >= costs[0] - 1e-9 * max(1.0, abs(costs[0])):
            i = 0
        return cands[i], i == 0


class MPCBase:
    """Common bookkeeping of both optimisers: parameters, warm start, fallback, the plan.

    Parameters
    ----------
    model : StateSpaceModel
        The prediction model.
    settings : MPCSettings, optional
        Horizons, weights and bounds (default MPCSettings()).
    limits : sma_lab.plants.base.PlantLimits, optional
        The plant's limits, filling the bounds left at None (default: the paper's 1 A supply,
        PlantLimits(u_max=1.0), and no output range).
    """

    name = "MPC"

    def __init__(self, model: StateSpaceModel, settings: MPCSettings | None = None,
                 limits: PlantLimits | None = None):
        if not isinstance(model, StateSpaceModel):
            raise ValueError("MPC model must be a sma_lab.models.StateSpaceModel")
        self.model = model
        settings = MPCSettings() if settings is None else settings
        if not isinstance(settings, MPCSettings):
            raise ValueError("MPC settings must be an MPCSettings")
        self.limits = PlantLimits(u_max=1.0) if limits is None else limits
        self.settings = settings.resolved(self.limits)
        self.problem = MPCProblem(model, self.settings)
        self.reset()

    def reset(self):
        """Forget the warm start (call between independent runs)."""
        self._z = np.zeros(self.problem.nz)
        self._lam_x = np.zeros(self.problem.nz)
        self._lam_g = np.zeros(self.problem.lbg.size)

    def _params(self, x_hat, u_prev, y_ref):
        x_hat = np.asarray(x_hat, dtype=float)
        if x_hat.shape != (self.model.nx,) or not np.isfinite(x_hat).all():
            raise ValueError(f"x_hat must be a finite vector of shape ({self.model.nx},)")
        return self.problem.parameters(x_hat, check_number("u_prev", u_prev), check_number("y_ref", y_ref))

    def _shifted(self):
        """The previous plan moved one sample ahead (last increment 0), slack reset to 0."""
        Nc = self.problem.Nc
        z = np.zeros(self.problem.nz)
        z[:Nc - 1] = self._z[1:Nc]
        return z

    def _result(self, z, p, success, iterations, t, status) -> MPCStep:
        s = self.settings
        Nc = self.problem.Nc
        u_prev = p[self.model.nx]
        if success:
            # IPOPT relaxes bounds by ~1e-8; clip so the applied input meets them exactly (plain
            # floats: np.clip on scalars costs ~3 us a call here)
            u = min(max(float(u_prev) + min(max(float(z[0]), s.du_min), s.du_max), s.u_min), s.u_max)
        else:  # safe input: hold the previous one (clipped), start the next solve cold
            u = min(max(float(u_prev), s.u_min), s.u_max)
            z = np.zeros(self.problem.nz)
            self.reset()
        u_plan, y_plan = self.problem.plan(z, p)
        slack = float(z[Nc]) if self.problem.nz > Nc else 0.0
        return MPCStep(u, np.asarray(z[:Nc], dtype=float), u_plan.ravel(), y_plan.ravel(), bool(success),
                       int(iterations), float(t), status, max(slack, 0.0))



class MPC(MPCBase):
    """The NLP solved by IPOPT, warm-started from the shifted solution (module docstring).

    MPC(model, settings=None, limits=None) (MPCBase); solve(x_hat, u_prev, y_ref) -> MPCStep.
    """

    name = "MPC"

    def __init__(self, model: StateSpaceModel, settings: MPCSettings | None = None,
                 limits: PlantLimits | None = None):
        with deferred_signals():  # CasADi swallows a Ctrl-C met while it converts numpy (_signals)
            super().__init__(model, settings, limits)
            # on numpy buffers (sma_lab._casadi_eval): a call converts nothing
            self.solver = NumericFunction(build_ipopt(self.problem, self.settings, warm=True))
            self._cold = NumericFunction(build_ipopt(self.problem, self.settings, warm=False))

    def solve(self, x_hat, u_prev, y_ref) -> MPCStep:
        """The input to apply now, given the estimate, the previous input and the reference.

        Parameters
        ----------
        x_hat : array_like
            State estimate (nx,) [degC, operator units].
        u_prev : float
            The input applied over the last sample [A^2].
        y_ref : float
            Stiffness reference [N/m].

        Returns
        -------
        MPCStep
            The input and the solver's statistics.
        """
        p = self._params(x_hat, u_prev, y_ref)
        pb = self.problem
        t0 = time.perf_counter()
        z0, shifted = pb.best_start(self._shifted(), p)
        lam_x, lam_g = (self._lam_x, self._lam_g) if shifted else (np.zeros(pb.nz), np.zeros(pb.lbg.size))
        sol, st = call_solver(self.solver, x0=z0, p=p, lbx=pb.lbx, ubx=pb.ubx, lbg=pb.lbg,
                              ubg=pb.ubg, lam_x0=lam_x, lam_g0=lam_g)
        iters = st.get("iter_count", 0)
        if not st["success"]:
            # A warm start can stall when the reference jumps while the input sits on a bound;
            # one cold solve from du = 0 with IPOPT's default barrier start recovers it.
            sol, st = call_solver(self._cold, x0=np.zeros(pb.nz), p=p, lbx=pb.lbx, ubx=pb.ubx, lbg=pb.lbg,
                                  ubg=pb.ubg)
            iters += st.get("iter_count", 0)
            if not st["success"] and not shifted:  # last try: cold, from the best candidate plan
                sol, st = call_solver(self._cold, x0=z0, p=p, lbx=pb.lbx, ubx=pb.ubx, lbg=pb.lbg, ubg=pb.ubg)
                iters += st.get("iter_count", 0)
        t = time.perf_counter() - t0
        ok = bool(st["success"])
        z = sol["x"].ravel()
        if ok:
            self._z = z
            self._lam_x = sol["lam_x"].ravel()
            self._lam_g = sol["lam_g"].ravel()
        return self._result(z, p, ok, iters, t, st["return_status"])


def build_ipopt(problem: MPCProblem, s: MPCSettings, warm: bool = True):
    """The IPOPT solver of the MPC's NLP (built once; parameters enter at call time).

    warm=True: start from the given primal and dual point with a small barrier parameter (the
    shifted previous solution is close to the new optimum); warm=False: IPOPT's defaults without
    second-order corrections (the retry of a failed warm solve: where the optimum sits at the kink
    of an operator that starts to move, the corrections can cycle to the iteration limit, where the
    plain line search converges).
    """
    ca = problem.ca
    nlp = {"x": problem.z, "p": problem.p, "f": problem.cost, "g": problem.g}
    # MUMPS without its permuting and scaling pass: the KKT matrix of this small, banded NLP is
    # well scaled already (weights normalised by the output and input ranges), and on a
    # warm-started solve of one or two iterations that pass was a large share of the time.
    ipopt = {"print_level": 0, "sb": "yes", "max_iter": s.max_iter, "tol": s.tol,
             "mumps_permuting_scaling": 0, "mumps_scaling": 0}
    if warm:
        ipopt.update({"warm_start_init_point": "yes", "warm_start_bound_push": 1e-6,
                      "warm_start_mult_bound_push": 1e-6, "mu_init": 1e-3, "mu_strategy": "adaptive"})
    else:
        ipopt["max_soc"] = 0
    # calc_lam_p off: the multipliers of the parameters are never read, and computing them costs
    # one more derivative evaluation per solve (0.02-0.04 ms of ~1.5 in paired runs here)
    opts = {"expand": True, "print_time": False, "error_on_fail": False, "calc_lam_p": False,
            "ipopt": ipopt}
    if s.compiled:
        from .._casadi_compile import compiled_nlpsol

        return compiled_nlpsol("mpc_warm" if warm else "mpc_cold", "ipopt", nlp, opts)
    return ca.nlpsol("mpc_warm" if warm else "mpc_cold", "ipopt", nlp, opts)
