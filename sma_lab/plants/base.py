"""The interface every plant implements and every loop and controller relies on.

A plant is a bench with a supply, a thermocouple and a stiffness measurement, TCLab style:

    reading = plant.reset()        back to t = 0; the first reading
    reading = plant.step(u)        hold u = I^2 [A^2] for one period Ts [s]; the readings at its end
    state = plant.true_state()     the hidden truth (simulators only: plots and metrics, never a controller)

with the attributes ``Ts`` [s], ``limits`` (PlantLimits: the input range a controller may command)
and ``sensors`` (SensorSpec: the instruments' datasheet noise and lag).

**The input, once for the whole package: u = I^2 [A^2]**, the square of the supply current. Joule
heating is proportional to it and the thermal model is linear in it (docs/paper_notes.md section 1),
so every model, estimator and controller works in u. It lies in [0, I_max^2] for a supply of I_max
[A] that can only heat; a plant clips what it is given to that range, as a real supply does, and
its Reading reports the current actually delivered. Controllers take their bounds from
``plant.limits`` (never a typed 1 A^2), and normalise their weights by its span.

Implementations: sma_lab.plants.rig.Rig (the physics-based virtual bench), sma_lab.plants.paper.
PaperPlant (the paper's SGPI state-space model with its noise), and the serial bench.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from typing import Protocol, runtime_checkable

import numpy as np

from .._checks import check_number


@dataclass(frozen=True)
class Reading:
    """One sample of the bench's instruments at time t.

    Parameters
    ----------
    t : float
        Time since reset [s].
    current_A : float
        Current the supply delivered during the period that ended at t [A] (after its clip).
    T_meas : float
        Thermocouple reading [degC].
    length_m : float
        Measured spring length [m] (NaN for a plant without a length sensor).
    y_meas : float
        Measured stiffness [N/m] (eq. 16 of the measured length on a bench).
    """

    t: float
    current_A: float
    T_meas: float
    length_m: float
    y_meas: float

    @property
    def u(self) -> float:
        """The input the supply delivered, u = I^2 [A^2]."""
        return self.current_A * self.current_A

    @classmethod
    def of(cls, T_meas: float, y_meas: float, t: float = 0.0, current_A: float = 0.0) -> Reading:
        """A reading of a temperature and a stiffness alone (no length sensor), e.g. to drive a
        controller from a model's output.

        Parameters
        ----------
        T_meas : float
            Temperature [degC].
        y_meas : float
            Stiffness [N/m].
        t : float
            Time [s].
        current_A : float
            The current delivered over the last period [A].

        Returns
        -------
        Reading
            The reading, length_m NaN.
        """
        return cls(t=float(t), current_A=float(current_A), T_meas=float(T_meas), length_m=math.nan,
                   y_meas=float(y_meas))


@dataclass(frozen=True)
class TrueState:
    """A plant's hidden state at time t (for plots, metrics and tests; a controller must not use it).

    Parameters
    ----------
    t : float
        Time since reset [s].
    T : float
        Spring temperature [degC].
    y : float
        True stiffness [N/m].
    T_sensor : float
        Thermocouple junction temperature [degC] (NaN when the plant models no sensor lag).
    xi : float
        Martensite fraction [-] (NaN for a plant without one).
    length_m : float
        True spring length [m] (NaN for a plant without one).
    x : numpy.ndarray or None
        The model state [T, w_1..w_n] of a state-space plant, else None.
    """

    t: float
    T: float
    y: float
    T_sensor: float = math.nan
    xi: float = math.nan
    length_m: float = math.nan
    x: np.ndarray | None = None

    @property
    def k(self) -> float:
        """The spring rate [N/m], the same number as y (the name the rig's physics uses)."""
        return self.y


@dataclass(frozen=True)
class PlantLimits:
    """What a controller may command, and what it can reach.

    Parameters
    ----------
    u_max : float
        Largest input u = I_max^2 [A^2] (> 0).
    u_min : float
        Smallest input [A^2], >= 0 (the supply cannot cool).
    y_min, y_max : float or None
        The reachable output range [N/m] once a model has been identified (cold and hot
        stiffness of the identified model), None before.
    """

    u_max: float
    u_min: float = 0.0
    y_min: float | None = None
    y_max: float | None = None

    def __post_init__(self):
        u_max = check_number("PlantLimits.u_max", self.u_max, positive=True)
        u_min = check_number("PlantLimits.u_min", self.u_min, nonneg=True)
        if u_min >= u_max:
            raise ValueError(f"PlantLimits: u_min ({u_min:g}) must be < u_max ({u_max:g}) [A^2]")
        object.__setattr__(self, "u_max", u_max)
        object.__setattr__(self, "u_min", u_min)
        if (self.y_min is None) != (self.y_max is None):
            raise ValueError("PlantLimits: give both y_min and y_max, or neither")
        if self.y_min is not None:
            lo = check_number("PlantLimits.y_min", self.y_min)
            hi = check_number("PlantLimits.y_max", self.y_max)
            if lo >= hi:
                raise ValueError(f"PlantLimits: y_min ({lo:g}) must be < y_max ({hi:g}) [N/m]")
            object.__setattr__(self, "y_min", lo)
            object.__setattr__(self, "y_max", hi)

    @property
    def I_max(self) -> float:
        """The supply's current limit sqrt(u_max) [A]."""
        return math.sqrt(self.u_max)

    @property
    def u_span(self) -> float:
        """u_max - u_min [A^2]: the scale controllers normalise their input weights by."""
        return self.u_max - self.u_min

    @property
    def y_span(self) -> float:
        """y_max - y_min [N/m] (ValueError before identification)."""
        if self.y_min is None:
            raise ValueError("PlantLimits: the output range is not known before a model is identified")
        return self.y_max - self.y_min

    def with_output_range(self, y_min: float, y_max: float) -> PlantLimits:
        """A copy with the identified output range [N/m]."""
        return replace(self, y_min=float(y_min), y_max=float(y_max))

    def clip(self, u: float) -> float:
        """u clipped to [u_min, u_max] [A^2]."""
        return min(max(float(u), self.u_min), self.u_max)


@dataclass(frozen=True)
class SensorSpec:
    """The instruments as their datasheets state them (what an estimator may assume).

    Parameters
    ----------
    T_std : float
        Thermocouple noise standard deviation [degC], >= 0.
    y_std : float
        Stiffness measurement noise standard deviation [N/m], >= 0.
    T_lag_s : float
        Thermocouple first-order time constant [s], >= 0 (0: no lag).
    """

    T_std: float
    y_std: float
    T_lag_s: float = 0.0

    def __post_init__(self):
        for name in ("T_std", "y_std", "T_lag_s"):
            object.__setattr__(self, name, check_number(f"SensorSpec.{name}", getattr(self, name),
                                                        nonneg=True))


@runtime_checkable
class Plant(Protocol):
    """The plant protocol (module docstring): reset, step(u), true_state, Ts, limits, sensors."""

    Ts: float
    limits: PlantLimits
    sensors: SensorSpec

    def reset(self) -> Reading: ...

    def step(self, u: float) -> Reading: ...

    def true_state(self) -> TrueState: ...


class Simulated:
    """What a simulated plant shares with a bench that must be closed: ``close()`` (nothing to
    release) and the context manager, so that code written for a bench (``plant.close()``,
    ``with open_plant(...) as plant``) runs unchanged on a simulator."""

    def close(self) -> None:
        """Nothing to release (a simulator).

        Returns
        -------
        None
        """

    def __enter__(self):
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def check_input(u) -> float:
    """A plant's input as a float: a finite number (a one-element array is unwrapped).

    Parameters
    ----------
    u : object
        The requested input u = I^2 [A^2].

    Returns
    -------
    float
        u (not yet clipped to the supply's range).
    """
    if isinstance(u, np.ndarray) and u.size == 1 and u.dtype.kind in "iuf":
        u = u.item()  # a controller's 1-element array
    return check_number("u", u)
