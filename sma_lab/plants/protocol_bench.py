"""The bench side of the SMA bench line protocol (docs/bench_protocol.md): the state machine.

:class:`BenchProtocol` is the bench's state machine (parsing, replies, replay memory, watchdog,
over-temperature cut-off, emergency off) over a :class:`BenchHardware` (set the current, read the
sensors, a clock). It is the same machine as the firmware's ``firmware/sma_bench/protocol.c``:
the test suite runs one transcript through both and compares the bytes. An emulator
(sma_lab.plants.emulator) gives it a simulated bench. The framing, numbers and reply formats it
shares with the host side are in sma_lab.plants.protocol.
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass
from typing import Protocol, runtime_checkable

from .protocol import (
    _IDENT_KEYS,
    _U32,
    BLOCKING_FAULTS,
    MAX_REQUEST_LENGTH,
    PROTOCOL_VERSION,
    Ack,
    ErrorCode,
    Flag,
    Hello,
    Ident,
    _first_token_is_off,
    _fmt_fixed,
    _parse_line,
    _Parsed,
    _Reject,
    _to_fixed,
    format_error,
    format_reply,
    frame,
)


# --- the bench side -----------------------------------------------------------------------------
@dataclass(frozen=True)
class SensorValues:
    """One reading of the bench's instruments, as the hardware delivers it to the protocol.

    Parameters
    ----------
    T_degC : float
        Thermocouple temperature [degC]; NaN for a thermocouple fault.
    length_m : float
        Spring length [m]; NaN for a length sensor fault.
    current_A : float
        Current delivered (RMS) [A]; NaN for a current sensor fault.
    """

    T_degC: float
    length_m: float
    current_A: float


@runtime_checkable
class BenchHardware(Protocol):
    """What :class:`BenchProtocol` drives: a supply, the instruments and a clock.

    ``set_current(current_A)`` sets the supply [A] (0: off); ``read_sensors(n)`` returns the
    :class:`SensorValues` of sample number ``n``; ``now_ms()`` is the bench clock [ms] (an integer;
    taken modulo 2^32); ``on_reset()`` is called by RST after the current is off (an emulator puts
    its simulation back to the start).
    """

    def set_current(self, current_A: float) -> None:
        """Set the supply's current.

        Parameters
        ----------
        current_A : float
            The current to deliver from now on [A], 0 for off (a multiple of 1 mA).

        Returns
        -------
        None
        """

    def read_sensors(self, n: int) -> SensorValues:
        """Read the instruments for sample number ``n``.

        Parameters
        ----------
        n : int
            The sample's number since the last reset (a lockstep emulator steps its simulation for
            n >= 1 and reports the initial state for n = 0).

        Returns
        -------
        SensorValues
            The readings (degC, m, A; NaN for a failed sensor).
        """

    def now_ms(self) -> int:
        """The bench clock.

        Returns
        -------
        int
            Milliseconds since any fixed origin (taken modulo 2^32).
        """

    def on_reset(self) -> None:
        """RST's hook, called after the current is turned off (an emulator restarts its simulation).

        Returns
        -------
        None
        """


@dataclass(frozen=True)
class BenchConfig:
    """What a bench reports in ``ID?`` and enforces. Defaults: the firmware's bench_config.h.

    Parameters
    ----------
    model : str
        Model name (printable, no spaces, at most 16 characters).
    firmware : str
        Firmware version (same rules).
    I_max_A : float
        Largest current a SET may request [A] (> 0, a multiple of 1 mA).
    T_max_degC : float
        Over-temperature cut-off [degC] (a multiple of 0.01 degC).
    watchdog_ms : int
        Watchdog timeout [ms] (> 0).
    min_period_ms : int
        Shortest sampling period with fresh readings [ms] (> 0).
    T_resolution_degC : float
        Thermocouple resolution [degC].
    length_resolution_m : float
        Length resolution [m].
    current_resolution_A : float
        Current resolution [A].
    extra : tuple of (str, str)
        Keys appended to the ``ID?`` reply after the standard ones, in this order (an emulator's
        ``clock=lockstep``, a bench's load and unloaded length: docs/bench_protocol.md section 4).
        Keys are letters, digits and ``_`` starting with a lower-case letter (units as in
        ``imax_A``), not a standard key; values printable without spaces, ``*`` or ``=``.
    """

    model: str = "SMA-BENCH-UNO"
    firmware: str = "1.0.0"
    I_max_A: float = 1.2
    T_max_degC: float = 120.0
    watchdog_ms: int = 1000
    min_period_ms: int = 100
    T_resolution_degC: float = 0.25
    length_resolution_m: float = 1e-6
    current_resolution_A: float = 1e-3
    extra: tuple = ()

    def __post_init__(self):
        extra = tuple(self.extra)
        for item in extra:
            if not (isinstance(item, tuple) and len(item) == 2 and all(isinstance(x, str) for x in item)):
                raise ValueError(f"BenchConfig.extra must hold (key, value) string pairs, got {item!r}")
            key, value = item
            if not re.fullmatch(r"[a-z][A-Za-z0-9_]*", key) or key in _IDENT_KEYS:
                raise ValueError(f"BenchConfig.extra: key {key!r} must be letters, digits and '_' starting "
                                 f"with a lower-case letter, and not one of the standard keys")
            if not re.fullmatch(r"[\x21-\x29\x2b-\x3c\x3e-\x7e]+", value):
                raise ValueError(f"BenchConfig.extra: value {value!r} of {key!r} must be printable "
                                 f"without spaces, '*' or '='")
        if len({k for k, _ in extra}) != len(extra):
            raise ValueError("BenchConfig.extra: a key appears twice")
        object.__setattr__(self, "extra", extra)
        for name in ("model", "firmware"):
            v = getattr(self, name)
            if not isinstance(v, str) or not re.fullmatch(r"[\x21-\x29\x2b-\x7e]{1,16}", v):
                raise ValueError(f"BenchConfig.{name} must be 1-16 printable characters without spaces "
                                 f"or '*', got {v!r}")
        for name in ("I_max_A", "T_max_degC", "T_resolution_degC", "length_resolution_m",
                     "current_resolution_A"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
                raise ValueError(f"BenchConfig.{name} must be a finite number, got {v!r}")
        if self.I_max_A <= 0:
            raise ValueError(f"BenchConfig.I_max_A must be > 0, got {self.I_max_A!r}")
        for name in ("watchdog_ms", "min_period_ms"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, int) or not 0 < v < _U32:
                raise ValueError(f"BenchConfig.{name} must be an integer in 1 .. 2^32-1 [ms], got {v!r}")

    def ident(self, seq: int) -> Ident:
        """The ID reply of a bench with this configuration.

        Parameters
        ----------
        seq : int
            The request's sequence number.

        Returns
        -------
        Ident
            Its fields, rounded to the wire's resolution.
        """
        return Ident(seq=seq, model=self.model, firmware=self.firmware, protocol=PROTOCOL_VERSION,
                     I_max_A=_to_fixed(self.I_max_A, 1000) / 1000,
                     T_max_degC=_to_fixed(self.T_max_degC, 100) / 100,
                     watchdog_ms=self.watchdog_ms, min_period_ms=self.min_period_ms,
                     T_resolution_degC=_to_fixed(self.T_resolution_degC, 100) / 100,
                     length_resolution_m=_to_fixed(self.length_resolution_m, 1_000_000) / 1_000_000,
                     current_resolution_A=_to_fixed(self.current_resolution_A, 1000) / 1000,
                     extra=self.extra)


class BenchProtocol:
    """The bench's state machine: requests in, replies out (the firmware's protocol.c in Python).

    Current off at start-up; each request line gets exactly one reply line (an empty line none).
    The bench remembers its last request and reply: the same request again (same sequence number,
    same bytes) is answered from memory and not executed again. The watchdog turns the current off
    and latches WATCHDOG when the current is on and no valid request arrived for more than
    ``watchdog_ms``; a temperature above ``T_max_degC`` turns it off and latches OVER_TEMPERATURE;
    OFF (in any form, checksum or not) turns it off and latches EMERGENCY_OFF; RST clears them
    (OVER_TEMPERATURE only once the last valid reading is at or below T_max).
    A thermocouple or current-sensor fault turns the current off and refuses SET while it lasts.

    Parameters
    ----------
    config : BenchConfig
        Identity and limits.
    hardware : BenchHardware
        The supply, instruments and clock.
    """

    def __init__(self, config: BenchConfig, hardware: BenchHardware):
        if not isinstance(config, BenchConfig):
            raise ValueError(f"config must be a BenchConfig, got {type(config).__name__}")
        for name in ("set_current", "read_sensors", "now_ms"):
            if not callable(getattr(hardware, name, None)):
                raise ValueError(f"hardware must provide {name}() (see BenchHardware)")
        self.config, self.hardware = config, hardware
        self._imax = _to_fixed(config.I_max_A, 1000)
        self._tmax = _to_fixed(config.T_max_degC, 100)
        self._setpoint = 0
        self._latched = 0
        self._faults = 0
        self._last_T: int | None = None
        self._n = 0
        self._buf = bytearray()
        self._overflow = False
        self._last_req: bytes | None = None
        self._last_seq = -1
        self._last_reply = ""
        self._current_off()
        self._t0 = self._now()
        self._last_valid = self._t0
        self._valid = 0

    # --- state ----------------------------------------------------------------------------------
    @property
    def flags(self) -> Flag:
        """The status flags now (latched trips and live sensor faults)."""
        return Flag(self._latched | self._faults)

    @property
    def setpoint_A(self) -> float:
        """The current setpoint [A] (0 after any trip)."""
        return self._setpoint / 1000

    @property
    def valid_requests(self) -> int:
        """How many valid requests (the watchdog's signs of life, replays included) arrived so far."""
        return self._valid

    @property
    def sample_number(self) -> int:
        """The number the next sample will carry (0 after reset)."""
        return self._n

    def _now(self) -> int:
        return int(self.hardware.now_ms()) % _U32

    def _current_off(self) -> None:
        self._setpoint = 0
        self.hardware.set_current(0.0)

    # --- the hardware's entry points --------------------------------------------------------------
    def hello(self) -> str:
        """The line the bench sends after it starts.

        Returns
        -------
        str
            ``HELLO - model=.. fw=.. proto=1*CC`` (no newline).
        """
        return format_reply(Hello(self.config.model, self.config.firmware, PROTOCOL_VERSION))

    def tick(self) -> None:
        """Run the watchdog check at the bench clock's time (the firmware's main loop calls it).

        Returns
        -------
        None
        """
        self._tick_at(self._now())

    def _tick_at(self, now: int) -> None:
        if self._setpoint > 0 and (now - self._last_valid) % _U32 > self.config.watchdog_ms:
            self._latched |= Flag.WATCHDOG
            self._current_off()

    def trip_watchdog(self) -> None:
        """Trip the watchdog now if it is armed (the current is on): current off, WATCHDOG latched.

        The firmware trips it from :meth:`tick` on its own clock; an emulator whose clock is virtual
        (lockstep) calls this from a wall-clock timer instead, so a host that falls silent is cut
        off as on a real bench.

        Returns
        -------
        None
        """
        if self._setpoint > 0:
            self._latched |= Flag.WATCHDOG
            self._current_off()

    def emergency_off(self) -> None:
        """Emergency off (an OFF request or a panel button): current off, EMERGENCY_OFF latched.

        Returns
        -------
        None
        """
        self._latched |= Flag.EMERGENCY_OFF
        self._current_off()

    def monitor(self, values: SensorValues) -> None:
        """Take a fresh reading into account (the firmware's periodic conversion, and every READ).

        Records the live sensor faults (NaN readings), cuts the current on a thermocouple or
        current-sensor fault, and latches OVER_TEMPERATURE above T_max.

        Parameters
        ----------
        values : SensorValues
            The reading.

        Returns
        -------
        None
        """
        self._monitor(self._fixed_values(values))

    @staticmethod
    def _fixed_values(values: SensorValues) -> tuple[int | None, int | None, int | None]:
        return (_to_fixed(values.T_degC, 100), _to_fixed(values.length_m, 1_000_000),
                _to_fixed(values.current_A, 1000))

    def _monitor(self, fixed: tuple[int | None, int | None, int | None]) -> None:
        T, L, I = fixed
        f = (Flag.TC_FAULT if T is None else 0) | (Flag.LENGTH_FAULT if L is None else 0) | (
            Flag.CURRENT_FAULT if I is None else 0)
        self._faults = int(f)
        if T is not None:
            self._last_T = T
            if T > self._tmax and not self._latched & Flag.OVER_TEMPERATURE:
                self._latched |= Flag.OVER_TEMPERATURE
                self._current_off()
        if self._faults & BLOCKING_FAULTS and self._setpoint > 0:
            self._current_off()

    def feed(self, data: bytes | str) -> list[str]:
        """Feed received bytes; reply lines for each line they complete.

        Parameters
        ----------
        data : bytes or str
            Received bytes (a str is encoded as Latin-1). One ``\\r`` just before a ``\\n`` is
            dropped (elsewhere it makes the line unreadable); a line longer than 64 characters is
            answered with ERR TOOLONG, unless its first word is OFF (obeyed: OK - OFF).

        Returns
        -------
        list of str
            The replies, in order, without newlines.
        """
        if isinstance(data, str):
            data = data.encode("latin-1")
        replies = []
        for byte in data:
            if byte == 0x0A:
                line, overflow = bytes(self._buf), self._overflow
                if not overflow and line.endswith(b"\r"):
                    line = line[:-1]
                if len(line) > MAX_REQUEST_LENGTH:
                    line, overflow = line[:MAX_REQUEST_LENGTH], True
                self._buf.clear()
                self._overflow = False
                reply = self._handle(line, overflow)
                if reply is not None:
                    replies.append(reply)
            elif len(self._buf) < MAX_REQUEST_LENGTH + 1:
                self._buf.append(byte)
            else:
                self._overflow = True
        return replies

    def handle_line(self, line: bytes | str) -> str | None:
        """Answer one complete request line.

        Parameters
        ----------
        line : bytes or str
            The line without its newline.

        Returns
        -------
        str or None
            The reply without newline; None for an empty line.
        """
        if isinstance(line, str):
            line = line.encode("latin-1")
        if b"\n" in line:
            raise ValueError("handle_line takes one line without its newline; use feed() for a stream")
        if self._buf or self._overflow:
            raise ValueError("a partial line is pending from feed(); finish it with feed(b'\\n')")
        replies = self.feed(line + b"\n")
        return replies[0] if replies else None

    # --- one line ---------------------------------------------------------------------------------
    def _handle(self, line: bytes, overflow: bool) -> str | None:
        now = self._now()
        self._tick_at(now)
        if not line and not overflow:
            return None
        is_off = _first_token_is_off(line)
        if is_off:
            self.emergency_off()
        got = _parse_line(line, overflow)
        if is_off:
            seq = got.seq if isinstance(got, _Parsed) else None
            return format_reply(Ack(seq, "OFF"))
        if isinstance(got, _Reject):
            return format_error(got.seq, got.code, got.text)
        if self._last_req is not None and self._last_seq == got.seq:
            if self._last_req == got.body:
                self._last_valid = now
                self._valid += 1
                return self._last_reply
            return format_error(got.seq, ErrorCode.SEQ, "sequence number reused by a different request")
        self._last_valid = now
        self._valid += 1
        reply = self._execute(got, now)
        self._last_req, self._last_seq, self._last_reply = got.body, got.seq, reply
        return reply

    def _execute(self, req: _Parsed, now: int) -> str:
        seq, cmd = req.seq, req.command
        if cmd == "ID?":
            return format_reply(self.config.ident(seq))
        if cmd == "SET":
            v = req.value_mA
            if v < 0:
                return format_error(seq, ErrorCode.RANGE, "current below 0 A")
            if v > self._imax:
                return format_error(seq, ErrorCode.RANGE, f"current {_fmt_fixed(v, 3)} A above I_max "
                                                          f"{_fmt_fixed(self._imax, 3)} A")
            if v > 0 and self._latched:
                return format_error(seq, ErrorCode.LATCHED, f"flags {int(self.flags):02X}; send RST")
            if v > 0 and self._faults & BLOCKING_FAULTS:
                return format_error(seq, ErrorCode.FAULT, f"flags {int(self.flags):02X}; current stays off")
            self._setpoint = v
            self.hardware.set_current(v / 1000)
            return format_reply(Ack(seq, "SET", v / 1000))
        if cmd == "READ":
            fixed = self._fixed_values(self.hardware.read_sensors(self._n))
            self._monitor(fixed)
            t = (self._now() - self._t0) % _U32
            T, L, I = fixed
            body = (f"S {seq} {self._n} {t} {_fmt_fixed(T, 2)} {_fmt_fixed(L, 3)} {_fmt_fixed(I, 3)} "
                    f"{int(self.flags):02X}")
            self._n = (self._n + 1) % _U32
            return frame(body)
        if cmd == "STAT":
            return frame(f"ST {seq} {(now - self._t0) % _U32} {_fmt_fixed(self._setpoint, 3)} "
                         f"{int(self.flags):02X}")
        # RST
        self._current_off()
        self._latched &= ~int(Flag.WATCHDOG | Flag.EMERGENCY_OFF)
        if not (self._last_T is not None and self._last_T > self._tmax):
            self._latched &= ~int(Flag.OVER_TEMPERATURE)
        self._n = 0
        on_reset = getattr(self.hardware, "on_reset", None)
        if callable(on_reset):
            on_reset()
        self._t0 = self._now()
        self._last_valid = self._t0
        return format_reply(Ack(seq, "RST"))


