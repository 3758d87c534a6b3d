"""The control lab's temperature loop (notebook 01b): a PID on the thermocouple, on any plant.

The lab closes its first loop on temperature, not stiffness: from u = I^2 to T the plant is linear
and first order (Joule heating against convection, plus the thermocouple's lag), so an FOPDT
model and the classic PI rules (sma_lab.control.fopdt) apply; the stiffness then follows the
temperature through the alloy's hysteresis, which the lab shows but does not control (notebook
06 closes the loop on stiffness).

- ``TemperaturePID``: a Controller (reset, step(reading, y_ref) -> (u, info), y_ref the
  temperature reference [degC]) acting on reading.T_meas, with the clamping anti-windup of
  sma_lab.control.pid.PID, or none: then the integrator never learns that the supply saturates
  (the supply alone clips), the textbook windup;
- ``setpoint_profile``: a staircase of temperature set points;
- ``run_temperature_loop``: the loop on a plant, through the Plant protocol only (the same code
  drives a real bench); records the commanded and delivered input and, on a simulator, the truth.
"""

from __future__ import annotations

import math

import numpy as np

from .._checks import check_number
from ..plants.base import PlantLimits, Reading
from .pid import PID, PIDGains


class TemperaturePID:
    """A PID on the measured temperature, a Controller of the Plant protocol.

    Parameters
    ----------
    gains : PIDGains
        Kp [A^2 per degC], Ti [s], Td [s], N.
    Ts : float
        Sampling period [s].
    limits : sma_lab.plants.base.PlantLimits
        The supply's range [u_min, u_max] [A^2] (``plant.limits``).
    anti_windup : bool
        True: the integrator is clamped while the output saturates (conditional integration,
        sma_lab.control.pid.PID). False: the PID itself is unbounded and only the supply clips
        (its command is clipped to the limits on the way out, but the integrator keeps
        integrating the error it cannot remove).

    Notes
    -----
    step(reading, y_ref) -> (u, info), y_ref the temperature reference [degC]: u [A^2] within the
    limits; info holds "u_cmd", the unclipped command [A^2], and "saturated".
    """

    name = "temperature PID"

    def __init__(self, gains: PIDGains, Ts: float, limits: PlantLimits, anti_windup: bool = True):
        if not isinstance(limits, PlantLimits):
            raise ValueError("limits must be a PlantLimits (plant.limits)")
        self.limits, self.anti_windup = limits, bool(anti_windup)
        lo, hi = (limits.u_min, limits.u_max) if self.anti_windup else (-math.inf, math.inf)
        self.pid = PID(gains, Ts, lo, hi)

    @property
    def gains(self) -> PIDGains:
        """The gains (PIDGains)."""
        return self.pid.gains

    def reset(self) -> None:
        """Clear the integrator and the derivative filter.

        Returns
        -------
        None
        """
        self.pid.reset()

    def step(self, reading: Reading, y_ref: float):
        """The input for this reading and temperature set point.

        Parameters
        ----------
        reading : sma_lab.plants.base.Reading
            The instruments now (T_meas is used).
        y_ref : float
            Temperature set point [degC].

        Returns
        -------
        tuple
            (u [A^2] within the limits, {"u_cmd": the PID's own output [A^2], "saturated": bool}).
        """
        v = self.pid.update(y_ref, reading.T_meas)
        u = self.limits.clip(v)
        return u, {"u_cmd": v, "saturated": self.pid.saturated if self.anti_windup else u != v}


def setpoint_profile(levels, hold_s: float, Ts: float) -> np.ndarray:
    """A staircase of set points, each held for hold_s seconds.

    Parameters
    ----------
    levels : sequence of float
        The set points in order [degC].
    hold_s : float
        How long each is held [s], > 0.
    Ts : float
        Sampling period [s], > 0.

    Returns
    -------
    numpy.ndarray
        One set point per sample (len(levels) round(hold_s/Ts),) [degC].
    """
    hold_s, Ts = check_number("hold_s", hold_s, positive=True), check_number("Ts", Ts, positive=True)
    levels = np.asarray(levels, float)
    if levels.ndim != 1 or levels.size == 0 or not np.all(np.isfinite(levels)):
        raise ValueError("levels must be a non-empty sequence of finite numbers [degC]")
    return np.repeat(levels, max(1, int(round(hold_s / Ts))))


def run_temperature_loop(plant, controller, T_ref) -> dict:
    """Run a temperature controller against a set-point sequence on a plant.

    Parameters
    ----------
    plant : sma_lab.plants.base.Plant
        Any plant: reset(), step(u) and, on a simulator, true_state() (a bench without it gives
        NaN truth).
    controller : object
        reset() and step(reading, T_ref) -> (u, info), e.g. TemperaturePID.
    T_ref : array_like
        Set point for each sample [degC] (N,).

    Returns
    -------
    dict
        t [s], T_ref, T_meas, T_true [degC], y_meas, y_true [N/m], u (delivered), u_cmd
        (commanded, unclipped when the controller reports it) [A^2], saturated (bool) (N,) and
        the supply's u_max [A^2]. Sample k: the reading at t_k, then u[k] held until t_{k+1}.
    """
    T_ref = np.asarray(T_ref, float)
    if T_ref.ndim != 1 or T_ref.size == 0:
        raise ValueError("T_ref must be a non-empty 1-d sequence of set points [degC]")
    n = T_ref.size
    out = {k: np.full(n, np.nan) for k in ("t", "T_meas", "T_true", "y_meas", "y_true", "u", "u_cmd")}
    sat = np.zeros(n, bool)
    controller.reset()
    r = plant.reset()
    truth = getattr(plant, "true_state", None)
    for k in range(n):
        out["t"][k], out["T_meas"][k], out["y_meas"][k] = r.t, r.T_meas, r.y_meas
        if truth is not None:
            s = truth()
            out["T_true"][k], out["y_true"][k] = s.T, s.y
        u, info = controller.step(r, T_ref[k])
        out["u_cmd"][k] = info.get("u_cmd", u) if isinstance(info, dict) else u
        sat[k] = bool(info.get("saturated", False)) if isinstance(info, dict) else False
        r = plant.step(u)
        out["u"][k] = r.u
    out.update(T_ref=T_ref, saturated=sat, u_max=float(plant.limits.u_max))
    return out


def step_metrics(t, T, T_ref, band: float = 2.0) -> list[dict]:
    """Overshoot and settling of each set-point step of a temperature record.

    Parameters
    ----------
    t : array_like
        Times [s] (N,).
    T : array_like
        Temperature [degC] (N,), measured or true.
    T_ref : array_like
        Set points [degC] (N,), a staircase.
    band : float
        Settling band [degC] (the response stays within +-band of the set point from the
        settling time on; a band of a few sensor noise standard deviations).

    Returns
    -------
    list of dict
        Per step: "from", "to" [degC], "overshoot_pct" (of the step's size, >= 0), "settling_s"
        (after the step, NaN when it never settles within the hold) and "iae" (integral of
        |T_ref - T| over the hold) [degC s].
    """
    t, T, T_ref = (np.asarray(a, float) for a in (t, T, T_ref))
    band = check_number("band", band, positive=True)
    Ts = float(np.median(np.diff(t))) if t.size > 1 else 0.0
    edges = np.concatenate([[0], np.nonzero(np.diff(T_ref))[0] + 1, [T_ref.size]])
    rows = []
    for a, b in zip(edges[:-1], edges[1:], strict=True):
        to = T_ref[a]
        start = T[a] if a == 0 else T_ref[a - 1]
        seg_t, seg = t[a:b] - t[a], T[a:b]
        size = to - start
        over = 0.0 if size == 0 else 100.0 * max(0.0, float(np.max((seg - to) * np.sign(size)))) / abs(size)
        outside = np.nonzero(np.abs(seg - to) > band)[0]
        settle = 0.0 if outside.size == 0 else (np.nan if outside[-1] + 1 >= seg.size
                                                 else float(seg_t[outside[-1] + 1]))
        rows.append({"from": float(start), "to": float(to), "overshoot_pct": over, "settling_s": settle,
                     "iae": float(np.sum(np.abs(to - seg)) * Ts)})
    return rows
