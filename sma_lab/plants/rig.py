"""The virtual test bench: a physical SMA spring under a hanging load (after the paper's Figure 5).

It is built from physics, not from the GPI model, so fitting a GPI/SGPI model to it is a real
identification problem:

- Joule heating and convection: the continuous thermal model of sma_lab.models.thermal
  (dT/dt = a T + b I^2 + c), integrated exactly between samples (zero-order hold).
- Martensite fraction xi(T) by Liang-Rogers (cosine) kinetics with A_s, A_f, M_s, M_f and
  memory of partial transformations: a reversal inside a band rescales the cosine law from the
  fraction at the reversal, so minor loops stay inside the major loop. Optionally the
  transformation temperatures shift with the wire's shear stress (coefficients C_A, C_M).
- Shear modulus mixed by martensite fraction, G = xi G_M + (1 - xi) G_A; spring rate
  k = G d^4 / (8 D^3 N); a hanging mass m gives F_l = m g and a length l_s = l_s0 + F_l / k.
- Sensors: a thermocouple (first-order lag and Gaussian noise) and a laser displacement sensor
  (Gaussian noise, then quantised to its resolution). The stiffness the bench reports is the
  paper's eq. 16 applied to the *measured* length: y = F_l / (l_s - l_s0).

A controller talks to it like to a real bench (TCLab style, the Plant protocol of
sma_lab.plants.base): ``rig.step(u)`` holds the input u = I^2 [A^2] for one sampling period and
returns the sensor readings. ``rig.true_state()`` is for plots and tests only.

Thermal numbers and the wire. The defaults are the paper's thermal model for the default wire
(d = 0.75 mm). Left unset (None), a_th and b_th follow the wire from there: per unit length the
convective loss h (pi d) over the heat capacity c_p rho (pi d^2/4) scales as 1/d, and the
resistance 4 rho_e/(pi d^2) over the heat capacity as 1/d^4, so a_th = a_ref d_ref/d and
b_th = b_ref (d_ref/d)^4; the coil (D_coil, n_coils) changes the wire's length only, which leaves
both unchanged. Given explicitly, they are held whatever the geometry (``thermal_source`` says which).

Units: SI for geometry and moduli (m, Pa, kg), degC for temperatures, s for time, A for current.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields, replace

import numpy as np

from .._checks import check_int, check_number, check_seed
from ..models import thermal
from ..params import PAPER
from .base import PlantLimits, Reading, SensorSpec, Simulated, TrueState, check_input
from .identification import IdentificationProtocol, run_identification

_PAPER_CT = thermal.ContinuousThermal.from_discrete(PAPER.thermal)
D_WIRE_REF = 0.75e-3  # [m] the wire the paper's thermal numbers describe (the default spring)


def _check_bands(t: dict, where: str) -> None:
    if not t["A_s"] < t["A_f"]:
        raise ValueError(f"{where}.A_s must be < A_f, got A_s = {t['A_s']:g}, A_f = {t['A_f']:g} degC")
    if not t["M_f"] < t["M_s"]:
        raise ValueError(f"{where}.M_f must be < M_s, got M_f = {t['M_f']:g}, M_s = {t['M_s']:g} degC")
    # a heating band that ends below the cooling band's start (or the reverse) is no loop
    if not (t["M_s"] < t["A_f"] and t["M_f"] < t["A_s"]):
        raise ValueError(f"{where}: transformation bands out of order (need M_s < A_f and M_f < A_s), "
                         f"got {t}")


@dataclass(frozen=True)
class RigParams:
    """Every physical parameter of the virtual bench (validated; errors name the field).

    Parameters
    ----------
    a_th : float or None
        Thermal pole a [1/s], < 0, of dT/dt = a T + b I^2 - a T_amb; None (default): the paper's
        (Section 4 read as forward Euler at Ts = 0.1 s, docs/paper_notes.md section 1: time
        constant 1.66 s) scaled to this wire by D_WIRE_REF/d_wire (module docstring).
    b_th : float or None
        Joule heating gain R/(c_p m) [degC/(s A^2)], > 0; None (default): the paper's scaled by
        (D_WIRE_REF/d_wire)^4. With both None and the default wire, T_ss(1 A) = 104.4 degC.
    T_amb : float
        Ambient air temperature [degC].
    I_max : float
        Current limit of the supply [A], > 0; inputs are clipped to u = I^2 in [0, I_max^2]
        (a unipolar supply).
    d_wire : float
        Wire diameter [m].
    D_coil : float
        Mean coil diameter [m], > d_wire (k = G d^4 / (8 D^3 N)).
    n_coils : float
        Number of active coils [-].
    G_A, G_M : float
        Shear modulus of austenite and of martensite [Pa].
    l_s0 : float
        Length of the unloaded spring at room temperature [m] (eq. 16).
    m_load : float
        Hanging mass [kg] (the paper's 250 g).
    g : float
        Gravity [m/s^2].
    A_s, A_f : float
        Austenite start/finish temperatures at zero stress [degC] (on heating), A_s < A_f.
    M_s, M_f : float
        Martensite start/finish temperatures at zero stress [degC] (on cooling), M_f < M_s.
    C_A, C_M : float or None
        Stress-influence coefficients [MPa/degC], or None (no stress shift, the default). When
        given, A_s and A_f shift up by tau/C_A and M_s, M_f by tau/C_M, with tau the wire's shear
        stress 8 F_l D / (pi d^3) [MPa].
    tc_noise : float
        Thermocouple noise standard deviation [degC], >= 0.
    tc_lag : float
        Thermocouple time constant [s], >= 0 (0: no lag).
    laser_noise : float
        Laser noise standard deviation [m], >= 0.
    laser_res : float
        Laser resolution [m], >= 0 (0: no quantisation).

    Notes
    -----
    The defaults give k = 80.6 N/m cold (martensite) and 152.6 N/m hot (austenite), like the
    paper's [80.6, 153.3] N/m loop, under a shear stress of 89 MPa.
    """

    a_th: float | None = None
    b_th: float | None = None
    T_amb: float = 20.0
    I_max: float = 1.0
    d_wire: float = 0.75e-3
    D_coil: float = 6.0e-3
    n_coils: float = 30.0
    G_A: float = 25.0e9
    G_M: float = 13.2e9
    l_s0: float = 30.0e-3
    m_load: float = 0.250
    g: float = 9.81
    A_s: float = 60.0
    A_f: float = 80.0
    M_s: float = 55.0
    M_f: float = 40.0
    C_A: float | None = None
    C_M: float | None = None
    tc_noise: float = 0.2
    tc_lag: float = 0.2
    laser_noise: float = 20e-6
    laser_res: float = 10e-6

    def __post_init__(self):
        for f in fields(self):
            v = getattr(self, f.name)
            if v is None and f.name in ("C_A", "C_M", "a_th", "b_th"):
                continue
            object.__setattr__(self, f.name, check_number(f"RigParams.{f.name}", v))
        if self.a_th is not None and self.a_th >= 0:
            raise ValueError(f"RigParams.a_th must be < 0 (heat is lost to the air), got {self.a_th!r}")
        if self.b_th is not None and self.b_th <= 0:
            raise ValueError(f"RigParams.b_th must be > 0, got {self.b_th!r}")
        for name in ("I_max", "d_wire", "D_coil", "n_coils", "G_A", "G_M", "l_s0", "m_load", "g"):
            if getattr(self, name) <= 0:
                raise ValueError(f"RigParams.{name} must be > 0, got {getattr(self, name)!r}")
        for name in ("tc_noise", "tc_lag", "laser_noise", "laser_res"):
            if getattr(self, name) < 0:
                raise ValueError(f"RigParams.{name} must be >= 0, got {getattr(self, name)!r}")
        for name in ("C_A", "C_M"):
            if getattr(self, name) is not None and getattr(self, name) <= 0:
                raise ValueError(f"RigParams.{name} must be > 0 [MPa/degC] or None, "
                                 f"got {getattr(self, name)!r}")
        if self.D_coil <= self.d_wire:
            raise ValueError(f"RigParams.D_coil must exceed d_wire, got {self.D_coil!r} <= {self.d_wire!r}")
        _check_bands(self.transformation_temperatures(), "RigParams")

    # --- derived quantities -----------------------------------------------------------------
    def with_(self, **changes) -> RigParams:
        """A copy with some fields changed (validated again)."""
        return replace(self, **changes)

    @property
    def thermal_pole(self) -> float:
        """The thermal pole a [1/s] in use: a_th, or the paper's scaled to this wire."""
        return self.a_th if self.a_th is not None else _PAPER_CT.a * (D_WIRE_REF / self.d_wire)

    @property
    def heating_gain(self) -> float:
        """The Joule heating gain b [degC/(s A^2)] in use: b_th, or the paper's scaled to this wire."""
        return self.b_th if self.b_th is not None else _PAPER_CT.b * (D_WIRE_REF / self.d_wire) ** 4

    @property
    def thermal_source(self) -> str:
        """Where the thermal numbers come from: given (held), or scaled from the wire diameter."""
        given = [n for n in ("a_th", "b_th") if getattr(self, n) is not None]
        scaled = [n for n in ("a_th", "b_th") if getattr(self, n) is None]
        parts = []
        if given:
            parts.append(f"{' and '.join(given)} given (held whatever the geometry)")
        if scaled:
            parts.append(f"{' and '.join(scaled)} scaled from the paper's thermal model to d_wire = "
                         f"{self.d_wire * 1e3:g} mm (reference {D_WIRE_REF * 1e3:g} mm)")
        return "; ".join(parts)

    def thermal_model(self) -> thermal.ContinuousThermal:
        """The continuous thermal model of the spring.

        Returns
        -------
        sma_lab.models.thermal.ContinuousThermal
            dT/dt = a T + b u + c with u = I^2 [A^2].
        """
        a = self.thermal_pole
        return thermal.ContinuousThermal(a=a, b=self.heating_gain, c=-a * self.T_amb)

    def steady_temperature(self, I: float) -> float:
        """The spring's equilibrium temperature at a constant current.

        Parameters
        ----------
        I : float
            Current [A].

        Returns
        -------
        float
            Temperature [degC].
        """
        return float(self.thermal_model().steady_state(float(I) ** 2))

    @property
    def F_load(self) -> float:
        """Load force F_l = m g [N]."""
        return self.m_load * self.g

    @property
    def shear_stress_MPa(self) -> float:
        """Wire shear stress under the load, tau = 8 F_l D / (pi d^3) [MPa] (no Wahl factor)."""
        return 8.0 * self.F_load * self.D_coil / (math.pi * self.d_wire**3) / 1e6

    def transformation_temperatures(self) -> dict:
        """The transformation temperatures under the load (shifted by tau/C when C_A, C_M are given).

        Returns
        -------
        dict
            A_s, A_f, M_s, M_f [degC].
        """
        tau = self.shear_stress_MPa
        dA = tau / self.C_A if self.C_A is not None else 0.0
        dM = tau / self.C_M if self.C_M is not None else 0.0
        return {"A_s": self.A_s + dA, "A_f": self.A_f + dA, "M_s": self.M_s + dM, "M_f": self.M_f + dM}

    def spring_rate(self, xi):
        """The spring rate k = G d^4 / (8 D^3 N) with G = xi G_M + (1 - xi) G_A.

        Parameters
        ----------
        xi : float or array_like
            Martensite fraction [-].

        Returns
        -------
        float or numpy.ndarray
            k [N/m].
        """
        G = xi * self.G_M + (1.0 - xi) * self.G_A
        return G * self.d_wire**4 / (8.0 * self.D_coil**3 * self.n_coils)

    @property
    def k_range(self) -> tuple[float, float]:
        """(k martensite, k austenite) [N/m]: the stiffness at xi = 1 and xi = 0."""
        return float(self.spring_rate(1.0)), float(self.spring_rate(0.0))

    def sensors(self) -> SensorSpec:
        """The instruments as a datasheet states them (what an estimator may assume).

        The stiffness noise is the laser's (noise and quantisation, sqrt(laser_noise^2 +
        laser_res^2/12)) carried through eq. 16, |dy/dl| = y^2 / F_l, at the middle of the
        spring's stiffness range [N/m].

        Returns
        -------
        SensorSpec
            T_std [degC], y_std [N/m], T_lag_s [s].
        """
        y_mid = 0.5 * sum(self.k_range)
        sigma_l = math.sqrt(self.laser_noise ** 2 + self.laser_res ** 2 / 12.0)
        return SensorSpec(T_std=self.tc_noise, y_std=y_mid ** 2 / self.F_load * sigma_l, T_lag_s=self.tc_lag)


DEFAULT_RIG = RigParams()

#: the example benches shipped with the package (sma_lab/data/rigs/<name>.json)
SHIPPED_RIGS = ("thick_wire", "slow_sensor")


def load_rig_params(path) -> RigParams:
    """RigParams from a JSON object of its fields (missing ones take the defaults).

    Parameters
    ----------
    path : str or pathlib.Path
        The JSON file.

    Returns
    -------
    RigParams
        The validated parameters; ValueError naming the file and the field otherwise.
    """
    from pathlib import Path

    from ..io import read_json

    path = Path(path)
    return _rig_params(read_json(path, "rig file"), str(path))


def shipped_rig(name: str) -> RigParams:
    """The parameters of an example bench shipped with the package (SHIPPED_RIGS).

    Parameters
    ----------
    name : str
        One of SHIPPED_RIGS.

    Returns
    -------
    RigParams
        Its parameters (read from the installed package's data, so a wheel install has them).
    """
    import json
    from importlib.resources import files

    from .._checks import check_choice

    check_choice("rig", name, SHIPPED_RIGS)
    res = files("sma_lab.data").joinpath(f"rigs/{name}.json")
    return _rig_params(json.loads(res.read_text(encoding="utf-8")), f"sma_lab/data/rigs/{name}.json")


def _rig_params(d, where: str) -> RigParams:
    if not isinstance(d, dict):
        raise ValueError(f"{where}: expected a JSON object of RigParams fields")
    names = {f.name for f in fields(RigParams)}
    unknown = sorted(set(d) - names)
    if unknown:
        raise ValueError(f"{where}: unknown RigParams field(s) {', '.join(unknown)} "
                         f"(known: {', '.join(sorted(names))})")
    try:
        return RigParams(**d)
    except ValueError as e:
        raise ValueError(f"{where}: {e}") from None


# --- Liang-Rogers kinetics ----------------------------------------------------------------------
class LiangRogers:
    """Martensite fraction xi in [0, 1] of a temperature history (Liang & Rogers 1990, cosine law).

    Major branches: heating xi = (1 + cos(pi (T - A_s)/(A_f - A_s)))/2 on [A_s, A_f], cooling
    1 - xi = (1 - cos(pi (T - M_f)/(M_s - M_f)))/2 on [M_f, M_s]. After a reversal at (T_r, xi_r)
    the law of the new direction is scaled so that it starts at xi_r: heating
    xi = xi_r f_A(T)/f_A(T_r), cooling 1 - xi = (1 - xi_r) h_M(T)/h_M(T_r). The fraction depends
    only on the reversal point and T (rate independent), so evaluating it at the ends of each
    sampling interval is exact while T moves monotonically within the interval.
    """

    def __init__(self, A_s: float, A_f: float, M_s: float, M_f: float, T0: float):
        _check_bands({"A_s": A_s, "A_f": A_f, "M_s": M_s, "M_f": M_f}, "LiangRogers")
        self.A_s, self.A_f, self.M_s, self.M_f = A_s, A_f, M_s, M_f
        self.reset(T0)

    def f_A(self, T):
        """Martensite left on the major heating branch at T (1 below A_s, 0 above A_f)."""
        x = (np.clip(T, self.A_s, self.A_f) - self.A_s) / (self.A_f - self.A_s)
        return 0.5 * (1.0 + np.cos(np.pi * x))

    def h_M(self, T):
        """Austenite left on the major cooling branch at T (1 above M_s, 0 below M_f)."""
        x = (np.clip(T, self.M_f, self.M_s) - self.M_f) / (self.M_s - self.M_f)
        return 0.5 * (1.0 - np.cos(np.pi * x))

    def reset(self, T0: float) -> float:
        """Start at T0 on the major heating branch (the spring was warmed from cold martensite)."""
        self.T = float(T0)
        self.xi = float(self.f_A(T0))
        self.direction = 0  # +1 heating, -1 cooling, 0 not moved yet
        self.T_r, self.xi_r = self.T, self.xi
        return self.xi

    def update(self, T: float) -> float:
        """Move to temperature T [degC]; returns the new martensite fraction."""
        T, self.xi, self.direction, self.T_r, self.xi_r = self.advance(
            float(T), self.T, self.xi, self.direction, self.T_r, self.xi_r)
        self.T, self.xi, self.direction = float(T), float(self.xi), int(self.direction)
        self.T_r, self.xi_r = float(self.T_r), float(self.xi_r)
        return self.xi

    def advance(self, T_new, T, xi, direction, T_r, xi_r):
        """The kinetics' one step for one state or a batch of states (arrays of one shape): the
        one implementation that ``update`` and the batch simulator (sma_lab.plants.batch) share.

        Parameters
        ----------
        T_new : float or numpy.ndarray
            The new temperature [degC].
        T, xi : float or numpy.ndarray
            The temperature [degC] and martensite fraction [-] before the step.
        direction : int or numpy.ndarray
            +1 heating, -1 cooling, 0 not moved yet.
        T_r, xi_r : float or numpy.ndarray
            The last reversal point (temperature [degC], fraction [-]).

        Returns
        -------
        tuple
            (T_new, xi, direction, T_r, xi_r) after the step.
        """
        heat, cool = T_new > T, T_new < T
        turn = (heat & (direction != 1)) | (cool & (direction != -1))
        T_r = np.where(turn, T, T_r)
        xi_r = np.where(turn, xi, xi_r)
        direction = np.where(heat, 1, np.where(cool, -1, direction))
        ref_A, ref_M = self.f_A(T_r), self.h_M(T_r)
        with np.errstate(divide="ignore", invalid="ignore"):
            # above A_f (ref = 0) every grain is austenite; below M_f (ref = 0) every one martensite
            xi_heat = np.where(ref_A > 0, xi_r * self.f_A(T_new) / ref_A, 0.0)
            xi_cool = np.where(ref_M > 0, 1.0 - (1.0 - xi_r) * self.h_M(T_new) / ref_M, 1.0)
        xi = np.where(heat, xi_heat, np.where(cool, xi_cool, xi))
        return T_new, xi, direction, T_r, xi_r


# --- the bench ----------------------------------------------------------------------------------
def _lag_gain(x: float, Ts: float) -> float:
    """(e^{x Ts} - 1)/x, with its limit Ts at x = 0 (stable for small x)."""
    return Ts if x == 0 else math.expm1(x * Ts) / x


class Rig(Simulated):
    """The virtual bench, a Plant (sma_lab.plants.base).

    Parameters
    ----------
    params : RigParams
        The bench's physics and instruments (default DEFAULT_RIG).
    seed : int
        Seed of the sensor noise (>= 0). Same seed, same readings.
    Ts : float
        Sampling period [s] (> 0).

    Notes
    -----
    reset(T0=None, seed=None) -> Reading at t = 0 (T0 defaults to the ambient temperature);
    step(u) -> Reading after one period Ts with u = I^2 [A^2] held; t: the current time [s];
    true_state() -> TrueState; limits: u in [0, I_max^2]; sensors: the instruments' datasheet.
    """

    def __init__(self, params: RigParams = DEFAULT_RIG, seed=0, Ts: float = 0.1):
        if not isinstance(params, RigParams):
            raise ValueError(f"params must be a RigParams, got {type(params).__name__}")
        seed = check_seed(seed)
        Ts = check_number("Ts", Ts, positive=True)
        self.params, self.seed, self.Ts = params, int(seed), float(Ts)
        self.limits = PlantLimits(u_max=params.I_max ** 2)
        self.sensors = params.sensors()
        self._model = params.thermal_model()
        self._zoh = self._model.discretize(self.Ts, "zoh")
        temps = params.transformation_temperatures()
        self._lr = LiangRogers(temps["A_s"], temps["A_f"], temps["M_s"], temps["M_f"], params.T_amb)
        self.reset()

    @property
    def t(self) -> float:
        """Time since reset [s]."""
        return self._k * self.Ts

    def reset(self, T0: float | None = None, seed=None) -> Reading:
        """Back to t = 0, the noise restarted from the seed.

        Parameters
        ----------
        T0 : float, optional
            Temperature [degC] (default ambient), of the spring and the thermocouple.
        seed : int, optional
            A new seed, which then sticks (a Monte Carlo run resets with seed=i).

        Returns
        -------
        Reading
            The instruments at t = 0.
        """
        T0 = self.params.T_amb if T0 is None else check_number("T0", T0)
        if seed is not None:
            self.seed = check_seed(seed)
        self._rng = np.random.default_rng(self.seed)
        self._k = 0
        self._T = self._T_tc = float(T0)
        self._lr.reset(T0)
        return self._measure(0.0)

    def step(self, u: float) -> Reading:
        """Hold u = I^2 [A^2] (clipped to [0, I_max^2]) for one period Ts; the readings at its end.

        Parameters
        ----------
        u : float
            The input u = I^2 [A^2].

        Returns
        -------
        Reading
            The instruments at the end of the period.
        """
        # the supply delivers a current: u is realised as I = sqrt(u), and heats as I^2
        I = math.sqrt(self.limits.clip(check_input(u)))
        u = I * I
        T0, Ts = self._T, self.Ts
        T1 = float(self._zoh.step(T0, u))
        # thermocouple: first-order lag driven by the exact exponential T(s) of this interval
        lag = self.params.tc_lag
        if lag == 0:
            self._T_tc = T1
        else:
            lam, a = 1.0 / lag, self._model.a
            T_ss = self._model.steady_state(u)
            decay = math.exp(-lam * Ts)
            self._T_tc = (T_ss + (self._T_tc - T_ss) * decay
                          + (T0 - T_ss) * lam * decay * _lag_gain(a + lam, Ts))
        self._T = T1
        self._lr.update(T1)
        self._k += 1
        return self._measure(I)

    def _true_length(self) -> float:
        p = self.params
        return p.l_s0 + p.F_load / float(p.spring_rate(self._lr.xi))

    def _measure(self, I: float) -> Reading:
        p = self.params
        # both draws every sample, so changing one noise level leaves the other's sequence alone
        n_T, n_l = self._rng.standard_normal(2)
        T_meas = self._T_tc + p.tc_noise * n_T
        length = self._true_length() + p.laser_noise * n_l
        if p.laser_res > 0:
            length = p.laser_res * round(length / p.laser_res)
        return Reading(t=self.t, current_A=I, T_meas=float(T_meas), length_m=float(length),
                       y_meas=stiffness_eq16(length, p))

    def true_state(self) -> TrueState:
        """The hidden state now (plots and tests only).

        Returns
        -------
        TrueState
            T, y (= the spring rate k), the thermocouple junction T_sensor, the martensite
            fraction xi and the true length.
        """
        xi = self._lr.xi
        return TrueState(t=self.t, T=self._T, y=float(self.params.spring_rate(xi)), T_sensor=self._T_tc,
                         xi=xi, length_m=self._true_length())


def stiffness_eq16(length_m, params: RigParams = DEFAULT_RIG):
    """The paper's eq. 16: y = F_l / (l_s - l_s0) [N/m] from a spring length l_s [m]."""
    y = params.F_load / (np.asarray(length_m, dtype=float) - params.l_s0)
    return float(y) if y.ndim == 0 else y


# --- protocol -----------------------------------------------------------------------------------
RECORD_COLUMNS = ("time_s", "current_A", "temperature_degC", "length_m", "stiffness_N_per_m")


@dataclass(frozen=True)
class RigRecord:
    """A tidy record of a bench run: equal-length numpy arrays, one row per sample.

    time_s [s]; current_A [A], the current applied from time_s[k] to time_s[k+1] (the
    convention of sma_lab.models.thermal.fit); temperature_degC: thermocouple [degC]; length_m: laser
    [m]; stiffness_N_per_m: eq. 16 of the measured length [N/m]. ``truth`` holds the hidden
    T [degC], xi [-] and k [N/m] when the record comes from the simulator (None when loaded from
    a file); ``meta`` says how it was made.
    """

    time_s: np.ndarray
    current_A: np.ndarray
    temperature_degC: np.ndarray
    length_m: np.ndarray
    stiffness_N_per_m: np.ndarray
    truth: dict | None = None
    meta: dict | None = None

    def __len__(self) -> int:
        return int(self.time_s.size)

    def as_dict(self) -> dict:
        """The measured columns as {name: array}."""
        return {c: getattr(self, c) for c in RECORD_COLUMNS}

    @property
    def Ts(self) -> float:
        """Sampling period [s] (from the first two samples)."""
        return float(self.time_s[1] - self.time_s[0])


def identification_experiment(params: RigParams = DEFAULT_RIG, seed=0, I: float | None = None,
                              Ts: float = 0.1, t_max: float = 60.0, rest_s: float = 1.0,
                              cool_margin: float = 1.0, decimate: int = 1) -> RigRecord:
    """The paper's identification run (Section 2.4): heat at constant current, then cool naturally.

    The spring rests at ambient for rest_s [s] with no current, is heated at I [A] (default the
    supply's limit I_max, the paper's "constant current" at full supply) until the
    *measured* (thermocouple) temperature reaches A_f, as an operator watching the display would
    switch off, then cools with the supply off until the measured temperature is within
    cool_margin [degC] of ambient. Because the thermocouple lags, the spring itself is a few
    degrees above A_f at switch-off: the record holds a full major loop (xi 1 -> 0 -> 1).

    The bench runs at Ts [s]; every decimate-th sample is recorded and the protocol decides only
    at recorded samples, so the recorded current is constant between recorded samples. Raises
    ValueError when I cannot heat the spring to A_f, or when the run would exceed t_max [s].

    The protocol itself is sma_lab.plants.identification.run_identification, the same code a
    serial bench runs (sma_lab.plants.bench.identify_bench); here it is given the rig's A_f (under
    its load) and its ambient T_amb, and records the rig's hidden state as well.
    """
    pr = _identification_protocol(params, I, t_max, rest_s, cool_margin, decimate)
    run = run_identification(Rig(params, seed=seed, Ts=Ts), pr, truth=True)
    rows, truth = run.rows, run.truth
    cols = np.array(rows).T
    tr = np.array(truth).T
    return RigRecord(*cols, truth={"T_degC": tr[0], "xi": tr[1], "k_N_per_m": tr[2]},
                     meta={"params": params, "seed": int(seed), "Ts": float(Ts * pr.decimate),
                           "I": float(pr.I),
                           "criterion": "measured temperature >= A_f, then <= T_amb + cool_margin",
                           "A_f": pr.A_f, "cool_margin": float(pr.cool_margin), "rest_s": float(pr.rest_s)})


def _identification_protocol(params: RigParams, I: float | None = None, t_max: float = 60.0,
                             rest_s: float = 1.0, cool_margin: float = 1.0,
                             decimate: int = 1) -> IdentificationProtocol:
    """The identification protocol on a rig (identification_experiment's arguments), checked."""
    if not isinstance(params, RigParams):
        raise ValueError(f"params must be a RigParams, got {type(params).__name__}")
    I = params.I_max if I is None else check_number("I", I)
    if not 0 < I <= params.I_max:
        raise ValueError(f"I must lie in (0, I_max = {params.I_max:g}] A, got {I!r}")
    t_max, cool_margin = check_number("t_max", t_max, positive=True), check_number(
        "cool_margin", cool_margin, positive=True)
    rest_s = check_number("rest_s", rest_s, nonneg=True)
    decimate = check_int("decimate", decimate, lo=1)
    A_f = params.transformation_temperatures()["A_f"]
    T_ss = params.steady_temperature(I)
    if T_ss < A_f + 3 * params.tc_noise + 1.0:
        raise ValueError(f"I = {I:g} A heats the spring only to T_ss = {T_ss:.1f} degC, "
                         f"not past A_f = {A_f:.1f} degC")
    return IdentificationProtocol(I=I, A_f=A_f, T_amb=params.T_amb, rest_s=rest_s,
                                  cool_margin=cool_margin, t_max=t_max, decimate=decimate)


# Inputs held by hold_experiment, as fractions of the supply's u_max = I_max^2: heating and
# cooling reversals inside the transformation bands, the kind the staircase's levels make.
HOLD_FRACTIONS = (0.5, 0.62, 0.42, 0.58, 0.33, 0.52, 0.38, 0.66, 0.47, 0.0)


def hold_experiment(params: RigParams = DEFAULT_RIG, seed=0, fractions=HOLD_FRACTIONS, hold_s: float = 20.0,
                    Ts: float = 0.1) -> RigRecord:
    """The identification run, then inputs held hold_s [s] each: partial loops the fit never saw.

    The identification (identification_experiment's protocol) leaves the spring cold after one
    major loop; then each input u = fraction * I_max^2 [A^2] is held for hold_s [s], long enough
    for the thermocouple to catch up with the spring. A hysteresis model identified from the
    major loop is judged here on the holds and reversals a staircase makes (notebook 06).

    Parameters
    ----------
    params : RigParams
        The rig.
    seed : int
        The rig's noise seed.
    fractions : sequence of float
        The held inputs as fractions of I_max^2, each in [0, 1].
    hold_s : float
        How long each is held [s], > 0.
    Ts : float
        Sampling period [s].

    Returns
    -------
    RigRecord
        The record with its truth; meta["holds_start"] is the index of the first held sample.
    """
    protocol = _identification_protocol(params)  # identification_experiment's run, its defaults
    if isinstance(fractions, (str, bytes)) or not hasattr(fractions, "__iter__"):
        raise ValueError(f"fractions must be a sequence of numbers in [0, 1], got {fractions!r}")
    fr = [check_number("fractions[]", f) for f in fractions]
    if not fr or any(not 0.0 <= f <= 1.0 for f in fr):
        raise ValueError(f"fractions must be a non-empty sequence of numbers in [0, 1], "
                         f"got {list(fractions)!r}")
    n = check_int("samples per hold", round(check_number("hold_s", hold_s, positive=True) / Ts), lo=1)
    rig = Rig(params, seed=seed, Ts=Ts)
    run = run_identification(rig, protocol, truth=True)
    rows, truth = [list(r) for r in run.rows], list(run.truth)
    start = len(rows)
    for f in fr:
        I = params.I_max * math.sqrt(f)
        for _ in range(n):
            rows[-1][1] = I  # the current a row holds until the next one
            r = rig.step(I * I)
            st = rig.true_state()
            rows.append([r.t, 0.0, r.T_meas, r.length_m, r.y_meas])
            truth.append((st.T, st.xi, st.k))
    cols, tr = np.array(rows).T, np.array(truth).T
    return RigRecord(*cols, truth={"T_degC": tr[0], "xi": tr[1], "k_N_per_m": tr[2]},
                     meta={"params": params, "seed": int(seed), "Ts": float(Ts), "I": float(params.I_max),
                           "holds_start": start, "fractions": fr, "hold_s": float(hold_s)})
