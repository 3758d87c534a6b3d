"""The paper's identification protocol (Section 2.4) on any plant: rest, heat, cool.

One implementation serves the virtual rig (sma_lab.plants.rig.identification_experiment) and a
serial bench (sma_lab.plants.bench.identify_bench, `sma-lab identify-bench`): the rule looks only
at what an operator watching the bench's display would see, the *measured* temperature and time.

1. **Rest**: no current until ``rest_s`` [s] have passed.
2. **Heat** at the constant current ``I`` [A] until the thermocouple reads ``A_f`` or more.
3. **Cool** with the supply off until the thermocouple reads ``T_amb + cool_margin`` or less.

The decision is taken at every recorded sample (every ``decimate``-th period) and holds until the
next one, so the recorded current is constant between recorded samples. A bench does not know its
spring's A_f (the caller gives it) nor, necessarily, its ambient temperature: with ``T_amb=None``
the ambient is the mean of the readings taken before the heating starts (the rest phase).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from .._checks import check_int, check_number


@dataclass(frozen=True)
class IdentificationProtocol:
    """The rule of the identification run (module docstring); validated, errors name the field.

    Parameters
    ----------
    I : float
        Heating current [A], > 0 (the caller checks it against the supply's limit).
    A_f : float
        Austenite finish temperature [degC]: the heating stops when the thermocouple reads it.
    T_amb : float or None
        Ambient temperature [degC]; None: the mean thermocouple reading before the heating starts.
    rest_s : float
        Rest before heating [s], >= 0.
    cool_margin : float
        The cooling ends within this much of ambient [degC], > 0.
    t_max : float
        Longest run [s], > 0: exceeding it is an error (the spring did not cool in time).
    decimate : int
        Record (and decide) every decimate-th sample, >= 1.
    """

    I: float
    A_f: float
    T_amb: float | None = None
    rest_s: float = 1.0
    cool_margin: float = 1.0
    t_max: float = 60.0
    decimate: int = 1

    def __post_init__(self):
        object.__setattr__(self, "I", check_number("I", self.I, positive=True))
        object.__setattr__(self, "A_f", check_number("A_f", self.A_f))
        # cool_margin first: the check against the ambient below uses it
        object.__setattr__(self, "cool_margin", check_number("cool_margin", self.cool_margin, positive=True))
        if self.T_amb is not None:
            object.__setattr__(self, "T_amb", check_number("T_amb", self.T_amb))
            if not self.T_amb + self.cool_margin < self.A_f:
                raise ValueError(f"A_f ({self.A_f:g} degC) must lie above T_amb + cool_margin "
                                 f"({self.T_amb:g} + {self.cool_margin:g} degC)")
        object.__setattr__(self, "rest_s", check_number("rest_s", self.rest_s, nonneg=True))
        object.__setattr__(self, "t_max", check_number("t_max", self.t_max, positive=True))
        object.__setattr__(self, "decimate", check_int("decimate", self.decimate, lo=1))


@dataclass(frozen=True)
class IdentificationRun:
    """What :func:`run_identification` recorded.

    Parameters
    ----------
    rows : list of tuple
        One (time_s [s], current_A [A], temperature_degC [degC], length_m [m],
        stiffness_N_per_m [N/m]) per recorded sample; current_A is held until the next row.
    truth : list of tuple or None
        (T [degC], xi [-], k [N/m]) of the plant's hidden state at each row, when asked for.
    T_amb : float
        The ambient temperature used [degC] (given, or measured during the rest).
    switch_off_s : float
        Time of the row at which the heating stopped [s] (NaN if it never started).
    """

    rows: list
    truth: list | None
    T_amb: float
    switch_off_s: float


def run_identification(plant, protocol: IdentificationProtocol, truth: bool = False) -> IdentificationRun:
    """Run the identification protocol on a plant, from its reset to the end of the cooling.

    Parameters
    ----------
    plant : sma_lab.plants.base.Plant
        The plant (reset here; its input is u = I^2 [A^2]).
    protocol : IdentificationProtocol
        The rule.
    truth : bool
        Record the plant's hidden state (``plant.true_state()``) at each row too.

    Returns
    -------
    IdentificationRun
        The recorded rows (and truth).

    Raises
    ------
    ValueError
        When protocol is not an IdentificationProtocol; when the ambient measured during the rest
        plus cool_margin is not below A_f; when the run would exceed ``protocol.t_max``. The plant
        is left as it is: a caller driving a real bench closes it (sma_lab.plants.bench.SerialBench
        turns the current off).
    """
    if not isinstance(protocol, IdentificationProtocol):
        raise ValueError(f"protocol must be an IdentificationProtocol, got {type(protocol).__name__}")
    pr, Ts, dec = protocol, plant.Ts, protocol.decimate
    reading = plant.reset()
    rows, hidden = [], []
    phase, current = "rest", 0.0
    T_amb, rest_T = pr.T_amb, []
    switch_off = math.nan
    while True:
        # decide (on recorded samples only) which current to hold until the next one
        if phase == "rest":
            rest_T.append(reading.T_meas)
            if reading.t >= pr.rest_s - 1e-9:
                phase = "heat"
                if T_amb is None:
                    T_amb = math.fsum(rest_T) / len(rest_T)
                    if not T_amb + pr.cool_margin < pr.A_f:
                        raise ValueError(f"A_f ({pr.A_f:g} degC) must lie above the measured ambient "
                                         f"{T_amb:.2f} degC + cool_margin {pr.cool_margin:g} degC")
        if phase == "heat" and reading.T_meas >= pr.A_f:
            phase, switch_off = "cool", reading.t
        current = pr.I if phase == "heat" else 0.0
        done = phase == "cool" and reading.T_meas <= T_amb + pr.cool_margin
        if truth:
            st = plant.true_state()
            hidden.append((st.T, st.xi, st.k))
        rows.append((reading.t, current, reading.T_meas, reading.length_m, reading.y_meas))
        if done:
            break
        if reading.t + dec * Ts > pr.t_max + 1e-9:
            raise ValueError(f"t_max = {pr.t_max:g} s reached before the spring cooled to ambient "
                             f"(phase '{phase}'); raise t_max")
        for _ in range(dec):
            reading = plant.step(current * current)
    return IdentificationRun(rows, hidden if truth else None, float(T_amb), float(switch_off))
