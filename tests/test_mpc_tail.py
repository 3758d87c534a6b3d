"""The MPC cost's tail (MPCSettings.tail_tau): the transient of the held input after the horizon,
in closed form, priced with the stage cost."""

import numpy as np
import pytest

from sma_lab.control.mpc import MPC, MPCSettings, tail_points
from sma_lab.models.augmented import AugmentedModel
from sma_lab.models.statespace import StateSpaceModel
from sma_lab.params import PAPER
from sma_lab.plants.base import PlantLimits

LIMITS = PlantLimits(u_max=1.0).with_output_range(80.6, 153.3)
SETTINGS = MPCSettings(Np=15, Nc=3, Q=1.0, R=0.05, weights="normalised", Q_terminal=3.0, du_max_frac=1.0)


def test_tail_points_are_a_quadrature_of_the_whole_tail():
    a_c = PAPER.thermal.a_c
    pts = tail_points(3.0, a_c)
    ms = [m for m, _ in pts]
    assert ms == sorted(ms) and len(set(ms)) == len(ms)
    assert ms[-1] == pytest.approx(3.0 / (1.0 - a_c))  # three thermal time constants
    assert sum(w for _, w in pts) == pytest.approx(ms[-1])  # the weights add up to the tail's samples
    assert all(w > 0 for _, w in pts)


def test_tail_output_runs_from_now_to_the_steady_output():
    m = AugmentedModel(PAPER, "output", 0.0, "current")
    cm = m.casadi()
    x = m.initial_state()
    x[m.i_dy] = 0.4
    ys = [float(cm.y_tail(x, 0.6, k)) for k in (0.0, 5.0, 20.0, 60.0, 2000.0)]
    # m = 0: one play step at the temperature now (a cold, virgin spring: its stiffness now)
    assert ys[0] == pytest.approx(m.output(x), abs=0.05)
    assert ys[-1] == pytest.approx(float(cm.y_ss(x, 0.6)), abs=1e-6)
    assert np.all(np.diff(ys) > 0)  # heating: the stiffness rises along the approach


def test_tail_prices_the_time_to_cross_the_dead_zone():
    """From a cold spring, 1.5 s of horizon sees no stiffening for any input: without the tail the
    terminal term picks the held input that ends at the reference, heating at a quarter of the
    supply; the tail sees that full power gets there sooner."""
    m = AugmentedModel(PAPER, "output", 0.0, "current")
    x = m.initial_state()
    without = MPC(m, SETTINGS, LIMITS).solve(x, 0.0, 100.0)
    with_tail = MPC(m, SETTINGS.with_(tail_tau=3.0), LIMITS).solve(x, 0.0, 100.0)
    assert without.success and with_tail.success
    assert without.u < 0.5
    assert with_tail.u > 0.9


def test_tail_needs_the_augmented_model_and_a_nonnegative_length():
    with pytest.raises(ValueError, match="tail_tau"):
        MPCSettings(tail_tau=-1.0)
    with pytest.raises(ValueError, match="y_tail"):
        MPC(StateSpaceModel(PAPER), SETTINGS.with_(tail_tau=3.0), LIMITS)


# The slow sensor's EKF-MPC (tail_tau = 3, KINK_PRESET below) on Table 5 seed 2, 160.2 s: the input has
# just reached 0 on the 138.8 -> 111.0 N/m step and the optimum sits where an operator starts to move.
KINK_STATE = [72.77000219335433, 3.3314015447024286, 3.058238314346885, 2.6430828104990973,
              2.2279055414104496, 1.8127309219294678, 1.3975622476885339, 0.9823995656598956,
              0.5672422054317262, 0.15208937347737883, -0.18228190966132607, 0.0001821625037373118,
              74.47962248864286, 4.17129096790858]


# The slow sensor's model and tuning when the case was found (its SGPI then from one swarm run,
# seed 0; the kit's model is now the best of identify.HEADLINE_RESTARTS runs): frozen here, so the
# case does not move when the rig is identified or tuned again.
KINK_PRESET = dict(
    thermal=dict(Ts=0.1, a_c=0.9657555736376874, b_c=0.11767302017585099, c_c=0.6826033068738544),
    hysteresis=dict(a0=0.5814375449266604, a1=0.18071969846243516, a2=-15.334476934757527,
                    a3=2.9730478475572495, b0=3.7194516315719093, b1=0.21356383555704314,
                    b2=-12.996624390127396, b3=-0.1853827069704867, rho=12.841154525819748,
                    tau=0.4973344757784962, c=0.41513219412449387),
    T0=20.01257302210934, output_range=(74.37116060474679, 141.6689135847419), R=0.0158113883008419,
    tail_tau=3.0)


def test_cold_retry_converges_where_second_order_corrections_cycle():
    import dataclasses

    import casadi as ca

    from sma_lab import pipeline as pl
    from sma_lab.control.mpc import build_ipopt
    from sma_lab.params import HysteresisParams, Preset, ThermalParams
    from sma_lab.plants.rig import shipped_rig

    k = KINK_PRESET
    preset = Preset(ThermalParams(**k["thermal"]), HysteresisParams(**k["hysteresis"]), T0=k["T0"],
                    source="the slow sensor's seed-0 fit")
    setup = pl.rig_setup(shipped_rig("slow_sensor"))
    limits = setup.limits.with_output_range(*k["output_range"])
    setup = dataclasses.replace(setup, preset=preset, limits=limits)
    mpc = pl.make_ekf_mpc(setup, pl.MPC_SETTINGS.with_(R=k["R"], tail_tau=k["tail_tau"])).mpc
    pb, s = mpc.problem, mpc.settings
    p = mpc._params(np.asarray(KINK_STATE), 0.00024347103537003534, 110.96)
    args = dict(x0=np.zeros(pb.nz), p=p, lbx=pb.lbx, ubx=pb.ubx, lbg=pb.lbg, ubg=pb.ubg)
    # IPOPT's defaults (second-order corrections on) cycle to the iteration limit here ...
    nlp = {"x": pb.z, "p": pb.p, "f": pb.cost, "g": pb.g}
    default = ca.nlpsol("d", "ipopt", nlp, {"expand": True, "print_time": False, "error_on_fail": False,
                                            "ipopt": {"print_level": 0, "sb": "yes", "max_iter": s.max_iter,
                                                      "tol": s.tol}})
    default(**args)
    assert default.stats()["return_status"] == "Maximum_Iterations_Exceeded"
    # ... the cold retry (without them) converges
    cold = build_ipopt(pb, s, warm=False)
    cold(**args)
    assert cold.stats()["success"], cold.stats()["return_status"]
