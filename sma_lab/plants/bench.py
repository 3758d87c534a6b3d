"""A real (or emulated) bench as a Plant: the line protocol of docs/bench_protocol.md over pyserial.

    with SerialBench("/dev/ttyACM0", F_load_N=2.4525, l_s0_m=0.030) as bench:   # an Arduino bench
        reading = bench.reset()
        reading = bench.step(0.64)          # hold I = 0.8 A for one period, the readings at its end

    SerialBench("socket://127.0.0.1:5000")  # `sma-lab emulate --listen 127.0.0.1:5000`

The URL is anything pyserial's ``serial_for_url`` opens: a device (``/dev/ttyACM0``, ``COM3``),
``socket://HOST:PORT``, ``rfc2217://``, ``loop://`` (a loopback, refused with a clear error: it
echoes the requests).

**The Plant interface** (sma_lab.plants.base): ``reset()`` is RST + READ (the reading at t = 0);
``step(u)`` is SET sqrt(u) (only when the current changes) + READ at the end of the period. The
bench's ``ID?`` reply gives the limits: ``limits.u_max = I_max^2``, ``Ts`` defaults to its
shortest period ``tmin_ms``. A bench has no hidden truth to show: ``has_truth`` is False and
``true_state()`` returns a TrueState of NaN (sma_lab.loop.run records NaN truth, plots stay empty
rather than fail). ``sensors`` is the constructor's SensorSpec, else the bench's resolutions as
its noise floor (quantisation noise res/sqrt(12) of the thermocouple and of the length carried
through eq. 16 at the stiffness read when connecting); pass your datasheet's numbers when you know
them. The stiffness is eq. 16, y = F_l / (l_s - l_s0), of the measured length: F_l and l_s0
come from the constructor (``F_load_N``, ``l_s0_m``) or, when the bench states them, from its
``ID?`` keys ``load_N`` and ``ls0_mm`` (the emulator does; firmware 1.0.0 does not, so pass them).
The measured length is put back on the sensor's resolution grid (res * round(l / res)), so an
emulated laser's readings arrive bit for bit.

**Timing.** A real bench runs in real time: the host paces its loop on its monotonic clock, each
READ is sent at t0 + k Ts, and ``timing`` records for every sample the deadline, the jitter (READ
sent minus deadline) and the round trip; a loop late by more than a period re-anchors its grid
(counted in ``stats['overruns']``) rather than catching up in a burst. A period longer than half
the bench's watchdog is filled with STAT keep-alives. An emulator that says ``clock=lockstep`` in
its ``ID?`` reply is not paced (each READ is one emulated period, however fast the host is) unless
``pace=True`` asks for it.

**Logging.** Every run (each ``reset()``) is logged as it happens, one flushed line per sample,
in the rig CSV format ``sma_lab.io.load_rig_csv`` and ``sma-lab fit`` read (time_s, current_A,
temperature_degC, length_mm, stiffness_N_per_m; comment lines say where the numbers come from).
time_s is the bench's own clock since RST; current_A[k] is the current the bench reports having
delivered from time_s[k] to time_s[k+1] (for the run's last row, the setpoint after it; the
current is then commanded to 0). ``log`` is a directory (one new ``bench-YYYYmmdd-HHMMSS.csv``
per run), a ``.csv`` path (this run there, later runs ``NAME-2.csv``, ...), or None (no log). An
existing file is never overwritten.

**Safety.** Every way out of a run commands the current to 0: an exception inside a bench call
(a garbled or missing reply after the retries, a refused request, a trip, a lost link, bad input),
Ctrl-C while a call runs, ``close()``, the end of a ``with`` block, the object's garbage
collection and the interpreter's exit (a notebook kernel shut down), through ``weakref.finalize``.
It is SET 0; if that is not acknowledged, OFF (the bench's emergency off); if the link is dead,
the bench's own watchdog turns the current off ``wdt_ms`` after the last request. Ctrl-C between
two bench calls leaves the bench holding its current until the ``with`` block ends or the
watchdog trips. Inputs above the bench's I_max are never sent: ``step`` clips them like every
plant (the Plant contract; counted in ``stats['clipped']``), ``set_current`` refuses them.
A trip the bench reports (watchdog, over-temperature, emergency off, a sensor fault) ends the run
with :class:`BenchTrip` naming it; the sample that showed it is logged first.
"""

from __future__ import annotations

import contextlib
import datetime as _dt
import math
import os
import re
import socket
import threading
import time
import weakref
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .._checks import check_int, check_number
from ..io import RIG_CSV_HEADER, rig_csv_row
from .base import PlantLimits, Reading, SensorSpec, TrueState, check_input
from .identification import IdentificationProtocol, run_identification
from .protocol import (
    BAUD_RATE,
    LATCHED_FLAGS,
    SENSOR_FAULTS,
    ClientCodec,
    ErrorCode,
    ErrorReply,
    Flag,
    Hello,
    Ident,
    ProtocolError,
    Sample,
    UnexpectedReplyError,
    encode_line,
    parse_reply,
    transact,
)
from .rig import RigRecord

DEFAULT_LOG_DIR = "bench_logs"
MAX_REPLY_BYTES = 192  # a reply line, newline included, fits in 192 bytes (docs/bench_protocol.md)
_POLL_S = 0.005  # the port's read timeout: how often a wait for a reply looks at its deadline
_U32 = 1 << 32

_FLAG_TEXT = {
    Flag.WATCHDOG: "the bench's watchdog turned the current off: no request reached it for more than "
                   "{wdt} ms (a stalled host or link)",
    Flag.OVER_TEMPERATURE: "the over-temperature cut-off turned the current off: the thermocouple read "
                           "{T} degC, above T_max = {tmax:.2f} degC",
    Flag.EMERGENCY_OFF: "emergency off (an OFF request or the bench's panel button)",
    Flag.TC_FAULT: "thermocouple fault (open, shorted or not answering): the bench keeps the current off",
    Flag.LENGTH_FAULT: "length sensor fault (out of range or not answering)",
    Flag.CURRENT_FAULT: "current sensor fault (not answering, saturated, or an open circuit): the bench "
                        "keeps the current off",
}


class BenchError(RuntimeError):
    """A bench run that cannot go on; the message names the problem and what became of the current."""


class BenchTrip(BenchError):
    """The bench turned the current off itself, or a sensor failed (the flags say which).

    Parameters
    ----------
    message : str
        What happened.
    flags : Flag
        The sample's status flags.
    """

    def __init__(self, message: str, flags: Flag):
        self.flags = Flag(flags)
        super().__init__(message)


class BenchLinkError(BenchError):
    """The link failed: no valid reply after the retries, the port closed, or the bench restarted."""


# --- the link: port, codec, the run's log; everything the finalizer needs --------------------------
class _RunLog:
    """One run's CSV, written and flushed line by line; the last sample waits for its current."""

    def __init__(self, path: Path, comments: list[str]):
        self.path = path
        self.fh = open(path, "x", encoding="utf-8", newline="\n")  # "x": never overwrite
        self.fh.write("".join(f"# {c}\n" for c in comments) + RIG_CSV_HEADER + "\n")
        self.fh.flush()
        self.rows = 0
        self.pending: Reading | None = None
        self.setpoint_after = 0.0  # [A] the current commanded after the pending sample

    def sample(self, reading: Reading, current_before: float | None) -> None:
        """A new sample: the previous one's row is complete with the current delivered since."""
        if self.pending is not None:
            self._row(self.pending, self.setpoint_after if current_before is None else current_before)
        self.pending, self.setpoint_after = reading, 0.0

    def _row(self, r: Reading, current: float) -> None:
        self.fh.write(rig_csv_row(r.t, current, r.T_meas, r.length_m, r.y_meas) + "\n")
        self.fh.flush()
        self.rows += 1

    def close(self, note: str) -> None:
        if self.fh.closed:
            return
        if self.pending is not None:
            self._row(self.pending, self.setpoint_after)
            self.pending = None
        stamp = _dt.datetime.now().isoformat(timespec="seconds")
        self.fh.write(f"# run ended {stamp}: {note}; {self.rows} rows\n")
        self.fh.flush()
        with contextlib.suppress(OSError):
            os.fsync(self.fh.fileno())
        self.fh.close()


class _Link:
    """The port and the codec, the retry rule, the safe-off and the shutdown (no reference to the
    SerialBench, so weakref.finalize can hold it)."""

    def __init__(self, port, url: str, timeout_s: float, retries: int):
        self.port, self.url = port, url
        self.timeout_s, self.retries = timeout_s, retries
        self.codec = ClientCodec()
        self.buf = bytearray()
        self.lock = threading.RLock()
        self.closed = False
        self.log: _RunLog | None = None
        self.closers: list = []  # extra clean-ups (an emulator open_plant started)
        self.watchdog_ms = 1000
        self.stats = {"requests": 0, "resends": 0, "timeouts": 0}

    def readline(self, timeout: float) -> bytes | None:
        deadline = time.monotonic() + timeout
        while True:
            i = self.buf.find(b"\n")
            if i >= 0:
                line = bytes(self.buf[:i])
                del self.buf[:i + 1]
                return line
            if len(self.buf) >= MAX_REPLY_BYTES:  # no newline where one must be: a garbled line
                line = bytes(self.buf)
                self.buf.clear()
                return line
            if time.monotonic() >= deadline:
                return None
            waiting = self.port.in_waiting
            self.buf += self.port.read(min(max(1, waiting), MAX_REPLY_BYTES))

    def request(self, command: str, current_A: float | None = None, retries: int | None = None,
                handshake: bool = False):
        """Send one request with the retry rule (protocol.transact); the decoded reply."""
        with self.lock:
            if self.closed:
                raise BenchLinkError(f"{self.url}: the link is closed")
            pending = self.codec.request(command, current_A)
            sends = 0

            def send(data: bytes) -> None:
                nonlocal sends
                sends += 1
                self.port.write(data)

            def receive() -> bytes | None:
                while True:
                    line = self.readline(self.timeout_s)
                    if line is None:
                        self.stats["timeouts"] += 1
                        return None
                    if not handshake:
                        return line
                    if line.rstrip(b"\r") == pending.line.encode("ascii"):
                        raise BenchLinkError(f"{self.url}: the request came back unchanged: this is a "
                                             "loopback or an echoing device, not a bench")
                    if not line.startswith(b"HELLO "):  # a HELLO before the first reply: skip it
                        return line

            try:
                return transact(send, receive, self.codec, pending,
                                self.retries if retries is None else retries)
            finally:
                self.stats["requests"] += 1
                self.stats["resends"] += max(0, sends - 1)

    def command_off(self) -> str:
        """Best effort: SET 0, else OFF; says what was achieved (for the error message)."""
        if self.closed:
            return "the link is closed"
        try:
            self.request("SET", 0.0, retries=2)
            return "current commanded to 0 (SET 0 acknowledged)"
        except Exception:  # any failure: fall back to the emergency off
            pass
        return self.send_off("SET 0 not acknowledged; emergency OFF sent")

    def send_off(self, done: str) -> str:
        """Write an OFF request without waiting for its reply (the bench obeys any OFF line)."""
        try:
            with self.lock:
                self.port.write(encode_line(self.codec.request("OFF").line))
            return done
        except Exception as e:
            return (f"could not command the current to 0 ({type(e).__name__}: {e}); the bench's watchdog "
                    f"turns it off {self.watchdog_ms} ms after the last request")

    def end_run(self, note: str) -> None:
        if self.log is not None:
            self.log.close(note)
            self.log = None

    def shutdown(self, note: str = "bench closed", quick: bool = False) -> None:
        with self.lock:
            if self.closed:
                return
            try:
                off = self.send_off("emergency OFF sent") if quick else self.command_off()
                self.end_run(f"{note}; {off}")
            finally:
                self.closed = True
                _close_port(self.port)
                for closer in self.closers:
                    with contextlib.suppress(Exception):
                        closer()


def _close_port(port) -> None:
    sock = getattr(port, "_socket", None)
    if isinstance(sock, socket.socket):
        # pyserial's socket:// handler sleeps 0.3 s after closing (for quick reconnects to slow
        # servers); close the socket here and mark the port closed instead
        with contextlib.suppress(OSError):
            sock.shutdown(socket.SHUT_RDWR)
        with contextlib.suppress(OSError):
            sock.close()
        port._socket = None
        port.is_open = False
        return
    with contextlib.suppress(Exception):
        port.close()


def _finalize(link: _Link) -> None:
    link.shutdown("bench released (garbage collection or interpreter exit)")


# --- the bench ------------------------------------------------------------------------------------
@dataclass(frozen=True)
class _Geometry:
    F_load_N: float
    l_s0_m: float
    source: str


def _check_socket_url(url: str) -> None:
    """A socket:// URL must name a host and a port in 1-65535 (pyserial's own messages for a bad
    one name its internals, not the URL's mistake)."""
    from urllib.parse import urlsplit

    if not url.strip().lower().startswith("socket://"):
        return
    try:
        parts = urlsplit(url.strip())
        port = parts.port
    except ValueError as e:
        raise ValueError(f"cannot open {url}: {e} (socket://HOST:PORT)") from None
    if not parts.hostname or port is None or not 1 <= port <= 65535:
        raise ValueError(f"cannot open {url}: a socket URL is socket://HOST:PORT, the port in 1-65535")


class SerialBench:
    """A bench over a serial link, a Plant (module docstring: interface, timing, logging, safety).

    Parameters
    ----------
    url : str
        What pyserial's serial_for_url opens: ``/dev/ttyACM0``, ``COM3``, ``socket://HOST:PORT``.
    Ts : float, optional
        Sampling period [s]; default the bench's shortest period (``tmin_ms``). Not below it; a
        lockstep emulator only runs at its own period.
    F_load_N : float, optional
        Load force F_l [N] of eq. 16 (default: the bench's ``load_N`` key; required otherwise).
    l_s0_m : float, optional
        Unloaded spring length l_s0 [m] of eq. 16 (default: the bench's ``ls0_mm`` key).
    I_max : float, optional
        A current limit [A] below the bench's own (default the bench's ``imax_A``).
    sensors : SensorSpec, optional
        The instruments' noise (default: from the bench's resolutions, module docstring).
    log : str or pathlib.Path or None
        Where runs are logged: a directory, a ``.csv`` file, or None for no log.
    pace : bool or None
        Pace the loop at Ts on the host clock; None: unless the bench says ``clock=lockstep``.
    timeout_s : float
        How long to wait for each reply before resending it [s] (> 0).
    retries : int
        Resends of a request before the link counts as failed (>= 0).
    boot_s : float, optional
        How long to wait for the bench's HELLO after opening the port [s]; the wait ends at the
        first HELLO. Default 2 s for a serial device (an Arduino reboots when its port opens),
        0 for ``socket://`` and ``loop://`` (a HELLO arriving later is skipped).
    """

    has_truth = False

    def __init__(self, url: str, *, Ts: float | None = None, F_load_N: float | None = None,
                 l_s0_m: float | None = None, I_max: float | None = None, sensors: SensorSpec | None = None,
                 log=DEFAULT_LOG_DIR, pace: bool | None = None, timeout_s: float = 0.1, retries: int = 3,
                 boot_s: float | None = None):
        if not isinstance(url, str) or not url.strip():
            raise ValueError(f"url must be a port name or URL such as /dev/ttyACM0 or socket://HOST:PORT, "
                             f"got {url!r}")
        Ts = None if Ts is None else check_number("Ts", Ts, positive=True)
        F_load_N = None if F_load_N is None else check_number("F_load_N", F_load_N, positive=True)
        l_s0_m = None if l_s0_m is None else check_number("l_s0_m", l_s0_m, positive=True)
        I_max = None if I_max is None else check_number("I_max", I_max, positive=True)
        if sensors is not None and not isinstance(sensors, SensorSpec):
            raise ValueError(f"sensors must be a SensorSpec, got {type(sensors).__name__}")
        if pace is not None and not isinstance(pace, bool):
            raise ValueError(f"pace must be True, False or None, got {pace!r}")
        timeout_s = check_number("timeout_s", timeout_s, positive=True)
        retries = check_int("retries", retries, lo=0)
        if boot_s is None:
            boot_s = 0.0 if url.strip().lower().startswith(("socket://", "loop://")) else 2.0
        boot_s = check_number("boot_s", boot_s, nonneg=True)
        self.url = url
        self._log_spec = self._check_log(log)

        try:
            import serial
        except ImportError:  # pragma: no cover - a runtime dependency
            raise ImportError("SerialBench needs pyserial: pip install pyserial") from None
        _check_socket_url(url)
        try:
            port = serial.serial_for_url(url, baudrate=BAUD_RATE, timeout=min(_POLL_S, timeout_s),
                                         write_timeout=1.0)
        except (serial.SerialException, ValueError, OSError) as e:
            raise ValueError(f"cannot open {url}: {e}") from None
        self._link = link = _Link(port, url, timeout_s, retries)
        self._finalizer = weakref.finalize(self, _finalize, link)
        try:
            self._handshake(boot_s, Ts, F_load_N, l_s0_m, I_max, sensors, pace)
        except BaseException:
            link.shutdown("connection refused by the host", quick=True)
            raise

    # --- opening ------------------------------------------------------------------------------------
    @staticmethod
    def _check_log(log):
        if log is None:
            return None
        if not isinstance(log, (str, os.PathLike)) or not str(log):
            raise ValueError(f"log must be a directory, a .csv file or None, got {log!r}")
        path = Path(log)
        if path.suffix.lower() == ".csv":
            if path.exists():
                raise FileExistsError(f"{path} exists: a bench log is never overwritten; choose another name")
            if path.parent.exists() and not path.parent.is_dir():
                raise ValueError(f"log: {path.parent} is not a directory")
        elif path.exists() and not path.is_dir():
            raise ValueError(f"log: {path} is a file; give a directory or a new .csv name")
        return path

    def _handshake(self, boot_s, Ts, F_load_N, l_s0_m, I_max, sensors, pace) -> None:
        link = self._link
        deadline = time.monotonic() + boot_s
        while time.monotonic() < deadline:  # an Arduino reboots on open and says HELLO when ready
            line = link.readline(min(0.05, max(deadline - time.monotonic(), 0.0)))
            if line is None:
                continue
            with contextlib.suppress(ProtocolError):
                if isinstance(parse_reply(line), Hello):
                    break
        link.buf.clear()
        with contextlib.suppress(Exception):
            link.port.reset_input_buffer()
        try:
            ident = link.request("ID?", handshake=True)
        except ProtocolError as e:
            raise BenchLinkError(f"{self.url}: no valid answer to ID? ({e}); is a bench speaking the sma-lab "
                                 f"protocol at {BAUD_RATE} baud there?") from None
        except OSError as e:
            raise BenchLinkError(f"{self.url}: the link failed during the handshake ({e})") from None
        self.ident: Ident = ident
        extra = dict(ident.extra)
        link.watchdog_ms = ident.watchdog_ms
        self.lockstep = extra.get("clock") == "lockstep"
        tmin = ident.min_period_ms / 1000.0
        if Ts is None:
            Ts = tmin
        elif self.lockstep and abs(Ts - tmin) > 1e-9:
            raise ValueError(f"Ts = {Ts:g} s: this lockstep emulator runs at its own period {tmin:g} s "
                             "(start it with another --Ts)")
        elif Ts < tmin - 1e-9:
            raise ValueError(f"Ts = {Ts:g} s is below the bench's shortest period tmin_ms = "
                             f"{ident.min_period_ms} ms")
        self.Ts = float(Ts)
        self.pace = (not self.lockstep) if pace is None else pace
        if I_max is not None and I_max > ident.I_max_A:
            raise ValueError(f"I_max = {I_max:g} A is above the bench's own limit imax_A = "
                             f"{ident.I_max_A:.3f} A")
        I_lim = ident.I_max_A if I_max is None else I_max
        self._imax_mA = min(int(round(ident.I_max_A * 1000)), int(math.floor(I_lim * 1000 + 1e-9)))
        if self._imax_mA <= 0:
            raise ValueError(f"I_max = {I_lim:g} A is below the bench's 1 mA resolution")
        self.limits = PlantLimits(u_max=(self._imax_mA / 1000.0) ** 2)
        self._geometry = self._resolve_geometry(extra, F_load_N, l_s0_m)
        # a first look at the bench: clears old trips (current off), reads the instruments
        self._request("RST")
        first = self._request("READ")
        self._raise_on_flags(first)
        self._t_ms = self._t_raw = first.t_ms
        self.sensors = sensors if sensors is not None else self._resolution_sensors(self._reading(first))
        self._running = False
        self._setpoint_mA = 0
        self._timing: dict[str, list] = {k: [] for k in ("deadline_s", "jitter_s", "round_trip_s", "slack_s")}
        self._extra_stats = {"clipped": 0, "overruns": 0, "keepalives": 0}
        self._last: Reading | None = None

    def _resolve_geometry(self, extra: dict, F_load_N, l_s0_m) -> _Geometry:
        src = []
        if F_load_N is None and "load_N" in extra:
            F_load_N = check_number(f"{self.url}: the bench's load_N", _float(extra["load_N"]), positive=True)
            src.append("F_l from the bench's ID? reply")
        elif F_load_N is not None:
            src.append("F_l given to SerialBench")
        if l_s0_m is None and "ls0_mm" in extra:
            l_s0_m = check_number(f"{self.url}: the bench's ls0_mm", _float(extra["ls0_mm"]),
                                  positive=True) / 1e3
            src.append("l_s0 from the bench's ID? reply")
        elif l_s0_m is not None:
            src.append("l_s0 given to SerialBench")
        missing = [n for n, v in (("F_load_N", F_load_N), ("l_s0_m", l_s0_m)) if v is None]
        if missing:
            raise ValueError(f"{self.url}: the bench does not state its load and unloaded spring length "
                             f"(ID? keys load_N, ls0_mm): pass {' and '.join(missing)} to compute the "
                             "stiffness by eq. 16")
        source = ("both from the bench's ID? reply" if all("ID?" in t for t in src)
                  else "both given to SerialBench" if not any("ID?" in t for t in src) else "; ".join(src))
        return _Geometry(F_load_N, l_s0_m, source)

    def _resolution_sensors(self, first: Reading) -> SensorSpec:
        g = self._geometry
        y = first.y_meas if math.isfinite(first.y_meas) and first.y_meas > 0 else math.nan
        sigma_l = self.ident.length_resolution_m / math.sqrt(12.0)
        y_std = y * y / g.F_load_N * sigma_l if math.isfinite(y) else 0.0
        return SensorSpec(T_std=self.ident.T_resolution_degC / math.sqrt(12.0), y_std=y_std, T_lag_s=0.0)

    # --- properties -----------------------------------------------------------------------------------
    @property
    def F_load_N(self) -> float:
        """Load force F_l of eq. 16 [N]."""
        return self._geometry.F_load_N

    @property
    def l_s0_m(self) -> float:
        """Unloaded spring length l_s0 of eq. 16 [m]."""
        return self._geometry.l_s0_m

    @property
    def closed(self) -> bool:
        """True once the bench is closed (the current off, the port released)."""
        return self._link.closed

    @property
    def log_path(self) -> Path | None:
        """The CSV of the run in progress (None between runs or without a log)."""
        return None if self._link.log is None else self._link.log.path

    @property
    def stats(self) -> dict:
        """Counters of the link and the loop: requests, resends, timeouts, clipped, overruns, keepalives."""
        return {**self._link.stats, **self._extra_stats}

    @property
    def timing(self) -> dict:
        """This run's timing per sample, numpy arrays [s]: deadline_s (since reset), jitter_s (READ
        sent minus its deadline; NaN when not paced), round_trip_s (READ's request to reply),
        slack_s (deadline minus the time step() was called: negative when the caller, e.g. a slow
        controller, was already late; NaN when not paced). Index 0 is the reset's sample."""
        return {k: np.asarray(v, dtype=float) for k, v in self._timing.items()}

    def jitter_stats(self, on_time_only: bool = False) -> dict:
        """The paced loop's jitter over this run.

        Parameters
        ----------
        on_time_only : bool
            Only the samples whose step() was called before its deadline (the link's and the
            pacing's own jitter, without a controller that overran its period).

        Returns
        -------
        dict
            {"steps", "median_ms", "p95_ms", "max_ms", "overruns", "late_calls"} (NaN statistics
            when not paced); late_calls counts steps called after their deadline.
        """
        tim = self.timing
        j, slack = tim["jitter_s"] * 1e3, tim["slack_s"]
        keep = np.isfinite(j) & ((slack >= 0) if on_time_only else True)
        j = j[keep]
        stat = (lambda f: float(f(j))) if j.size else (lambda f: math.nan)
        return {"steps": int(j.size), "median_ms": stat(np.median),
                "p95_ms": stat(lambda a: np.percentile(a, 95)), "max_ms": stat(np.max),
                "overruns": int(self._extra_stats["overruns"]), "late_calls": int(np.sum(slack < 0))}

    def __repr__(self) -> str:
        state = "closed" if self.closed else f"Ts={self.Ts:g} s, I_max={self.limits.I_max:.3f} A"
        return f"SerialBench({self.url!r}: {self.ident.model} fw {self.ident.firmware}, {state})"

    # --- requests ---------------------------------------------------------------------------------
    def _request(self, command: str, current_A: float | None = None):
        try:
            return self._link.request(command, current_A)
        except ErrorReply as e:
            if e.code == ErrorCode.LATCHED:  # a trip happened since the last sample
                m = re.search(r"flags ([0-9A-F]{2})", e.text)
                flags = Flag(int(m.group(1), 16)) if m else Flag(0)
                what = "; ".join(_FLAG_TEXT[f].split(":")[0] for f in _FLAG_TEXT if flags & f) or e.text
                raise BenchTrip(f"{self.url}: the bench refused {command} because a trip is latched "
                                f"({what}; flags {int(flags):02X})", flags) from None
            raise BenchError(f"{self.url}: the bench refused {command}: {e}") from None
        except UnexpectedReplyError as e:
            raise BenchLinkError(f"{self.url}: {e}") from None
        except ProtocolError as e:
            raise BenchLinkError(f"{self.url}: {e}") from None
        except OSError as e:
            raise BenchLinkError(f"{self.url}: the link was lost ({e})") from None

    def _raise_on_flags(self, sample: Sample) -> None:
        flags = sample.flags & (LATCHED_FLAGS | SENSOR_FAULTS)
        if not flags:
            return
        T = f"{sample.T_degC:.2f}"
        texts = [_FLAG_TEXT[f].format(wdt=self.ident.watchdog_ms, T=T, tmax=self.ident.T_max_degC)
                 for f in _FLAG_TEXT if flags & f]
        raise BenchTrip(f"{self.url}: {'; '.join(texts)} (flags {int(sample.flags):02X})", sample.flags)

    def _reading(self, s: Sample) -> Reading:
        g, res = self._geometry, self.ident.length_resolution_m
        L = s.length_m
        if math.isfinite(L) and res > 0:
            L = res * round(L / res)  # back on the sensor's grid: an emulated laser arrives bit for bit
        d = L - g.l_s0_m
        y = g.F_load_N / d if math.isfinite(d) and d != 0 else math.nan
        return Reading(t=self._t_ms / 1000.0, current_A=s.current_A, T_meas=s.T_degC, length_m=L, y_meas=y)

    @contextlib.contextmanager
    def _guard(self, what: str):
        """Any exception in a bench call: current to 0, the run's log closed, a clear error."""
        try:
            yield
        except BaseException as e:
            self._running = False
            off = self._link.command_off()
            self._setpoint_mA = 0
            note = f"{what} failed: {type(e).__name__}: {e}"
            self._link.end_run(f"{note}; {off}")
            if isinstance(e, BenchError):
                e.args = (f"{e.args[0] if e.args else ''}; {off}",)
            raise

    def _check_usable(self, what: str) -> None:
        if self._link.closed:
            raise ValueError(f"{what}: the bench {self.url} is closed")

    def _new_log(self) -> None:
        spec = self._log_spec
        if spec is None:
            return
        if spec.suffix.lower() == ".csv":
            candidates = [spec] + [spec.with_name(f"{spec.stem}-{i}{spec.suffix}") for i in range(2, 10000)]
        else:
            stamp = _dt.datetime.now().strftime("%Y%m%d-%H%M%S")
            candidates = [spec / f"bench-{stamp}.csv"] + [spec / f"bench-{stamp}-{i}.csv"
                                                          for i in range(2, 10000)]
        candidates[0].parent.mkdir(parents=True, exist_ok=True)
        g, idn = self._geometry, self.ident
        clock = ("lockstep emulator: each sample is one emulated period" if self.lockstep
                 else "the bench's own clock") + ("; paced by the host" if self.pace else "; not paced")
        comments = [
            f"sma-lab serial bench log (docs/bench_protocol.md): {self.url}, {idn.model} firmware "
            f"{idn.firmware}, protocol {idn.protocol}",
            f"run started {_dt.datetime.now().isoformat(timespec='seconds')}; Ts {self.Ts:g} s ({clock})",
            f"limits: I_max {self.limits.I_max:.3f} A, T_max {idn.T_max_degC:.2f} degC, watchdog "
            f"{idn.watchdog_ms} ms",
            f"stiffness = F_l / (length - l_s0), eq. 16, with F_l = {g.F_load_N:.10g} N and l_s0 = "
            f"{g.l_s0_m * 1e3:.10g} mm ({g.source})",
            "time_s: the bench's clock since RST; current_A[k]: the current the bench delivered from "
            "time_s[k] to time_s[k+1] (last row: the setpoint after it, then the current was commanded to 0)",
        ]
        for path in candidates:
            try:
                self._link.log = _RunLog(path, comments)
                return
            except FileExistsError:
                continue
        raise FileExistsError(f"{candidates[0]}: no free log name left")

    # --- the Plant interface ----------------------------------------------------------------------
    def reset(self) -> Reading:
        """Start a run: RST (current off, trips cleared, bench clock 0), READ; a new log file.

        Returns
        -------
        Reading
            The instruments at t = 0.
        """
        self._check_usable("reset")
        with self._guard("reset"):
            self._link.end_run("a new run started")
            self._running = False
            self._request("RST")
            self._setpoint_mA = 0
            sent = time.monotonic()
            sample = self._request("READ")
            back = time.monotonic()
            if sample.n != 0:
                raise BenchLinkError(f"{self.url}: the first sample after RST is number {sample.n}, not 0")
            self._t_ms = self._t_raw = sample.t_ms
            reading = self._reading(sample)
            self._t0 = self._t_start = sent
            self._k, self._n = 0, 0
            self._timing = {"deadline_s": [0.0], "jitter_s": [math.nan], "round_trip_s": [back - sent],
                            "slack_s": [math.nan]}
            self._new_log()
            if self._link.log is not None:
                self._link.log.sample(reading, None)
            self._last = reading
            self._raise_on_flags(sample)
            self._running = True
        return reading

    def step(self, u: float) -> Reading:
        """Hold u = I^2 [A^2] (clipped to [0, I_max^2], sent as I to 1 mA) for one period Ts.

        Parameters
        ----------
        u : float
            The input u = I^2 [A^2].

        Returns
        -------
        Reading
            The instruments at the end of the period (current_A: the current the bench delivered).
        """
        self._check_usable("step")
        if not self._running:
            raise ValueError(f"step: no run in progress on {self.url}; call reset() first")
        with self._guard("step"):
            called = time.monotonic()
            u = check_input(u)
            uc = self.limits.clip(u)
            if uc != u:
                self._extra_stats["clipped"] += 1
            mA = min(int(round(math.sqrt(uc) * 1000.0)), self._imax_mA)
            if mA != self._setpoint_mA:
                self._request("SET", mA / 1000.0)
                self._setpoint_mA = mA
            log = self._link.log
            if log is not None:
                log.setpoint_after = mA / 1000.0
            k = self._k + 1
            deadline = self._t0 + k * self.Ts
            if self.pace:
                self._wait_until(deadline)
            sent = time.monotonic()
            jitter = sent - deadline if self.pace else math.nan
            if self.pace and jitter > self.Ts:  # more than a period late: re-anchor, do not catch up
                self._t0 += jitter
                self._extra_stats["overruns"] += 1
            sample = self._request("READ")
            back = time.monotonic()
            if sample.n != (self._n + 1) % _U32:
                raise BenchLinkError(f"{self.url}: sample number {sample.n} follows {self._n}: the bench "
                                     "restarted or another host is driving it")
            self._t_ms += (sample.t_ms - self._t_raw) % _U32  # the bench clock, unwrapped
            self._t_raw = sample.t_ms
            reading = self._reading(sample)
            self._k, self._n = k, sample.n
            self._timing["deadline_s"].append(deadline - self._t_start)
            self._timing["jitter_s"].append(jitter)
            self._timing["round_trip_s"].append(back - sent)
            self._timing["slack_s"].append(deadline - called if self.pace else math.nan)
            if log is not None:
                delivered = sample.current_A if math.isfinite(sample.current_A) else mA / 1000.0
                log.sample(reading, delivered)
                # after this sample the bench holds mA, unless it has just turned the current off
                log.setpoint_after = 0.0 if sample.flags & (LATCHED_FLAGS | SENSOR_FAULTS) else mA / 1000.0
            self._last = reading
            self._raise_on_flags(sample)
        return reading

    def _wait_until(self, deadline: float) -> None:
        keep = self.ident.watchdog_ms / 2000.0  # [s] STAT keep-alives fill waits longer than this
        while True:
            left = deadline - time.monotonic()
            if left <= 0:
                return
            if left > keep:
                time.sleep(keep)
                st = self._request("STAT")
                self._extra_stats["keepalives"] += 1
                if st.flags & LATCHED_FLAGS:
                    raise BenchTrip(f"{self.url}: the bench tripped while the host waited for the next "
                                    f"sample (flags {int(st.flags):02X})", st.flags)
            else:
                time.sleep(left)
                return

    def true_state(self) -> TrueState:
        """A bench has no hidden truth to show (``has_truth`` is False): NaN, at the last sample's time.

        Returns
        -------
        TrueState
            t of the last reading [s]; T, y and the rest NaN.
        """
        return TrueState(t=math.nan if self._last is None else self._last.t, T=math.nan, y=math.nan)

    def set_current(self, I_A: float) -> None:
        """Set the supply's current now, outside the paced loop (a check of the wiring, a manual hold).

        Refused before anything is sent when above the bench's I_max (or the I_max given here); the
        run's log records the setpoint as the current after the last sample.

        Parameters
        ----------
        I_A : float
            Current [A], in [0, I_max] (to 1 mA).

        Returns
        -------
        None
        """
        self._check_usable("set_current")
        I_A = check_number("I_A", I_A, nonneg=True)
        mA = int(round(I_A * 1000.0))
        if mA > self._imax_mA:
            raise ValueError(f"I_A = {I_A:g} A is above the bench's I_max = {self._imax_mA / 1000:.3f} A: "
                             "refused, nothing sent")
        with self._guard("set_current"):
            self._request("SET", mA / 1000.0)
            self._setpoint_mA = mA
            if self._link.log is not None:
                self._link.log.setpoint_after = mA / 1000.0

    def end_run(self) -> None:
        """End the run in progress: current to 0, its log closed (the bench stays open for reset()).

        Returns
        -------
        None
        """
        if self._link.closed:
            return
        off = self._link.command_off()
        self._setpoint_mA = 0
        self._running = False
        self._link.end_run(f"run ended by the host; {off}")

    def close(self) -> None:
        """Current to 0, the run's log closed, the port released (idempotent).

        Returns
        -------
        None
        """
        self._running = False
        self._finalizer.detach()
        self._link.shutdown("bench closed")

    def __enter__(self) -> SerialBench:
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def _float(text: str) -> float:
    try:
        return float(text)
    except ValueError:
        return math.nan


# --- the identification protocol on a bench ------------------------------------------------------
def identify_bench(bench: SerialBench, A_f: float, I: float | None = None, T_amb: float | None = None,
                   rest_s: float = 1.0, cool_margin: float = 1.0, t_max: float = 60.0) -> RigRecord:
    """The paper's identification run on a bench (sma_lab.plants.identification, the rig's rule).

    Rest for rest_s, heat at I until the thermocouple reads A_f, cool until it reads T_amb +
    cool_margin; the bench logs every sample (``bench.log_path``) as it goes. The current is
    commanded to 0 at the end, also when the run fails.

    Parameters
    ----------
    bench : SerialBench
        An open bench.
    A_f : float
        The spring's austenite finish temperature [degC] (the bench cannot know it), below the
        bench's cut-off T_max.
    I : float, optional
        Heating current [A], at most the bench's I_max (default I_max); above it is refused
        before anything is sent.
    T_amb : float, optional
        Ambient temperature [degC] (default: the mean reading during the rest).
    rest_s : float
        Rest before heating [s].
    cool_margin : float
        The cooling ends this close to ambient [degC].
    t_max : float
        Longest run [s].

    Returns
    -------
    sma_lab.plants.rig.RigRecord
        The recorded samples (truth None; meta: source (the URL), bench, protocol numbers, the log's path).
    """
    if not isinstance(bench, SerialBench):
        raise ValueError(f"bench must be a SerialBench, got {type(bench).__name__}")
    A_f = check_number("A_f", A_f)
    if A_f >= bench.ident.T_max_degC:
        raise ValueError(f"A_f = {A_f:g} degC is not below the bench's over-temperature cut-off "
                         f"T_max = {bench.ident.T_max_degC:.2f} degC")
    I = bench.limits.I_max if I is None else check_number("I", I, positive=True)
    if I > bench.limits.I_max + 1e-12:
        raise ValueError(f"I = {I:g} A is above the bench's I_max = {bench.limits.I_max:.3f} A: refused, "
                         "nothing sent")
    protocol = IdentificationProtocol(I=I, A_f=A_f, T_amb=T_amb, rest_s=rest_s, cool_margin=cool_margin,
                                      t_max=t_max)
    log_path = None
    try:
        run = run_identification(bench, protocol)
        log_path = bench.log_path
    finally:
        log_path = log_path or bench.log_path
        bench.end_run()
    cols = np.array(run.rows).T
    return RigRecord(*cols, truth=None,
                     meta={"source": bench.url, "bench": f"{bench.ident.model} {bench.ident.firmware}",
                           "Ts": bench.Ts, "I": float(I), "A_f": A_f, "T_amb": run.T_amb,
                           "switch_off_s": run.switch_off_s, "cool_margin": protocol.cool_margin,
                           "rest_s": protocol.rest_s, "log": None if log_path is None else str(log_path),
                           "criterion": "measured temperature >= A_f, then <= T_amb + cool_margin"})
