"""The virtual rig behind the bench protocol, over TCP: ``sma-lab emulate --listen HOST:PORT``.

Each TCP connection is a fresh emulated bench: the firmware's state machine
(sma_lab.plants.protocol.BenchProtocol, byte for byte the firmware's replies) over a
:class:`RigHardware`, which runs the virtual rig (sma_lab.plants.rig.Rig) **in lockstep**
(docs/bench_protocol.md section 9): the bench clock is k Ts and moves only when a new READ sequence
number asks for a sample; the first READ after RST (or the connection) reports the rig's state at
reset, each later new READ steps the rig by one period with the current the supply holds. RST
resets the rig (its seed included). So ``SerialBench("socket://...")`` sees, for the same seed and
the same currents, the readings of ``Rig(params, seed, Ts)``: the length, the stiffness computed
from it and the current bit for bit, the temperature rounded to the wire's 0.01 degC, the time to
1 ms.

The emulator reproduces the firmware's safety behaviour: the over-temperature cut-off on every
sample (``T_max``, default the firmware's 120 degC), the current limit (the rig's I_max), and the
watchdog, on two clocks: the virtual one (a period longer than ``wdt_ms``) and the wall clock (no
valid request for ``wdt_ms`` of real time while the current is on, as a firmware whose host fell
silent), which never fires for a host that keeps talking and so leaves the readings deterministic.
The current is turned off when the client disconnects.

Its ``ID?`` reply states model ``SMA-EMU``, ``tmin_ms`` = its period, ``tres_degC`` 0.01 (the
emulated thermocouple is not quantised), ``lres_mm`` the laser's resolution, and three keys of its
own: ``clock=lockstep``, ``load_N`` (F_l) and ``ls0_mm`` (l_s0), which SerialBench uses for eq. 16.

Faults for tests and lessons (:class:`Faults`, seeded): lost and garbled lines in either
direction, a reply latency, and a disconnect after N request lines.
"""

from __future__ import annotations

import contextlib
import math
import socket
import threading
import time
from dataclasses import dataclass, field

import numpy as np

from .._checks import check_int, check_number, check_seed
from .protocol_bench import BenchConfig, BenchProtocol, SensorValues
from .rig import DEFAULT_RIG, Rig, RigParams

MODEL = "SMA-EMU"
MAX_ID_REPLY = 191  # characters of an ID reply before its newline (a reply fits in 192 bytes)


def _version() -> str:
    from importlib.metadata import PackageNotFoundError, version

    try:
        return version("sma-lab")
    except PackageNotFoundError:  # pragma: no cover - running from a source tree without install
        return "0"


@dataclass(frozen=True)
class Faults:
    """Link faults the emulator injects, drawn from their own seeded generator per connection.

    Parameters
    ----------
    drop_request, drop_reply : float
        Probability that a request line is lost before the bench reads it, or that a reply line
        is lost, in [0, 1).
    garble_request, garble_reply : float
        Probability that one bit of a line (not its newline) is flipped, in [0, 1).
    latency_s : float
        Delay before each reply is sent [s], >= 0.
    disconnect_after : int or None
        Close the connection after this many request lines (>= 1: the connection is closed once
        that line is answered), or never.
    seed : int
        Seed of the fault draws (the same seed, the same faults for the same traffic).
    """

    drop_request: float = 0.0
    drop_reply: float = 0.0
    garble_request: float = 0.0
    garble_reply: float = 0.0
    latency_s: float = 0.0
    disconnect_after: int | None = None
    seed: int = 0

    def __post_init__(self):
        for name in ("drop_request", "drop_reply", "garble_request", "garble_reply"):
            v = check_number(f"Faults.{name}", getattr(self, name), nonneg=True)
            if v >= 1:
                raise ValueError(f"Faults.{name} is a probability in [0, 1), got {v!r}")
            object.__setattr__(self, name, v)
        object.__setattr__(self, "latency_s", check_number("Faults.latency_s", self.latency_s, nonneg=True))
        if self.disconnect_after is not None:
            object.__setattr__(self, "disconnect_after",
                               check_int("Faults.disconnect_after", self.disconnect_after, lo=1))
        object.__setattr__(self, "seed", check_seed(self.seed, "Faults.seed"))

    @property
    def any(self) -> bool:
        """True when any fault is switched on."""
        return bool(self.drop_request or self.drop_reply or self.garble_request or self.garble_reply
                    or self.latency_s or self.disconnect_after is not None)


class RigHardware:
    """The bench hardware of BenchProtocol simulated by the virtual rig, in lockstep.

    Parameters
    ----------
    params : RigParams
        The rig.
    seed : int
        The rig's noise seed.
    Ts : float
        The emulated period [s], a whole number of milliseconds.
    """

    def __init__(self, params: RigParams = DEFAULT_RIG, seed=0, Ts: float = 0.1):
        self.Ts_ms = period_ms(Ts)
        self.rig = Rig(params, seed=seed, Ts=self.Ts_ms / 1000.0)
        self.current_A = 0.0
        self.history: list[tuple[float, str]] = []  # (current [A], who set it)
        self.source = "start-up"
        self.on_reset()

    def set_current(self, current_A: float) -> None:
        """Hold this current [A] from now on (the next emulated period uses it).

        Parameters
        ----------
        current_A : float
            The current [A], 0 for off.

        Returns
        -------
        None
        """
        self.current_A = float(current_A)
        self.history.append((self.current_A, self.source))

    def read_sensors(self, n: int) -> SensorValues:
        """Sample n: the state at reset for n = 0, else one rig period with the held current.

        Parameters
        ----------
        n : int
            The sample number since the last reset.

        Returns
        -------
        SensorValues
            Thermocouple [degC], length [m], the current delivered during the period [A].
        """
        if n == 0:
            r = self._r0
        else:
            r = self.rig.step(self.current_A * self.current_A)
            self._k += 1
        return SensorValues(r.T_meas, r.length_m, r.current_A)

    def now_ms(self) -> int:
        """The virtual bench clock, k Ts [ms].

        Returns
        -------
        int
            Milliseconds since the emulator's reset.
        """
        return self._k * self.Ts_ms

    def on_reset(self) -> None:
        """RST: the rig back to its initial state and seed, the clock to 0.

        Returns
        -------
        None
        """
        self._k = 0
        self._r0 = self.rig.reset()


def period_ms(Ts: float) -> int:
    """An emulated period as whole milliseconds (the bench clock's unit).

    Parameters
    ----------
    Ts : float
        The period [s], > 0.

    Returns
    -------
    int
        Ts in ms; ValueError unless it is a whole number of ms.
    """
    Ts = check_number("Ts", Ts, positive=True)
    ms = round(Ts * 1000.0)
    if ms < 1 or abs(Ts * 1000.0 - ms) > 1e-6:
        raise ValueError(f"Ts must be a whole number of milliseconds (the bench clock's unit), got {Ts!r} s")
    return int(ms)


def bench_config(params: RigParams = DEFAULT_RIG, Ts: float = 0.1, T_max: float = 120.0,
                 watchdog_ms: int = 1000) -> BenchConfig:
    """The emulator's identity and limits (what its ``ID?`` reply states).

    Parameters
    ----------
    params : RigParams
        The rig (I_max, the laser's resolution, F_l and l_s0).
    Ts : float
        The emulated period [s] (tmin_ms).
    T_max : float
        Over-temperature cut-off [degC].
    watchdog_ms : int
        Watchdog timeout [ms].

    Returns
    -------
    sma_lab.plants.protocol.BenchConfig
        The configuration, with the keys clock=lockstep, load_N and ls0_mm appended.
    """
    if not isinstance(params, RigParams):
        raise ValueError(f"params must be a RigParams, got {type(params).__name__}")
    T_max = check_number("T_max", T_max)
    watchdog_ms = check_int("watchdog_ms", watchdog_ms, lo=1)
    if period_ms(Ts) > watchdog_ms:  # the lockstep clock jumps a whole period at every sample
        raise ValueError(f"Ts = {Ts:g} s is longer than the watchdog ({watchdog_ms} ms): in lockstep every "
                         "sample would trip it")
    I_max = math.floor(params.I_max * 1000.0 + 1e-9) / 1000.0  # the wire's 1 mA, never above the rig's
    if I_max <= 0:
        raise ValueError(f"the rig's I_max ({params.I_max:g} A) is below the protocol's 1 mA")
    res = params.laser_res if params.laser_res >= 1e-6 else 1e-6
    cfg = BenchConfig(model=MODEL, firmware=_version(), I_max_A=I_max, T_max_degC=T_max,
                      watchdog_ms=watchdog_ms, min_period_ms=period_ms(Ts), T_resolution_degC=0.01,
                      length_resolution_m=res, current_resolution_A=0.001,
                      extra=(("clock", "lockstep"), ("load_N", f"{params.F_load:.10g}"),
                             ("ls0_mm", f"{params.l_s0 * 1e3:.10g}")))
    from .protocol import format_reply

    line = format_reply(cfg.ident(65535))
    if len(line) > MAX_ID_REPLY:
        raise ValueError(f"the emulator's ID reply would be {len(line)} characters, more than a reply "
                         f"line may hold ({MAX_ID_REPLY})")
    return cfg


@dataclass
class Connection:
    """What happened on one connection (for tests, lessons and the emulator's log).

    Parameters
    ----------
    peer : str
        The client's address.
    hardware : RigHardware
        The emulated bench (its ``current_A`` and ``history`` of set currents).
    protocol : BenchProtocol
        Its state machine (flags, setpoint).
    requests, replies : int
        Request lines received and reply lines sent.
    dropped, garbled : dict
        Lines lost or bit-flipped by the injected faults, {"request": n, "reply": n}.
    wall_watchdog_trips : int
        Watchdog trips by wall-clock time (no request within the watchdog, in real time).
    closed : str or None
        Why the connection ended (None while it is open).
    """

    peer: str
    hardware: RigHardware
    protocol: BenchProtocol
    requests: int = 0
    replies: int = 0
    dropped: dict = field(default_factory=lambda: {"request": 0, "reply": 0})
    garbled: dict = field(default_factory=lambda: {"request": 0, "reply": 0})
    wall_watchdog_trips: int = 0
    closed: str | None = None

    @property
    def current_A(self) -> float:
        """The current the emulated supply holds now [A]."""
        return self.hardware.current_A


class EmulatorServer:
    """A TCP server of emulated benches, one per connection, each on its own thread.

    Parameters
    ----------
    host : str
        Address to listen on (127.0.0.1: this machine only).
    port : int
        TCP port, 0 for any free one (see ``address`` / ``url``).
    params : RigParams
        The rig.
    seed : int
        The rig's noise seed (every connection starts from it).
    Ts : float
        The emulated period [s] (whole milliseconds).
    T_max : float
        Over-temperature cut-off [degC].
    watchdog_ms : int
        Watchdog timeout [ms] (virtual and wall clock).
    faults : Faults, optional
        Link faults to inject (default none).
    """

    def __init__(self, host: str = "127.0.0.1", port: int = 0, params: RigParams = DEFAULT_RIG, seed=0,
                 Ts: float = 0.1, T_max: float = 120.0, watchdog_ms: int = 1000,
                 faults: Faults | None = None):
        self.config = bench_config(params, Ts, T_max, watchdog_ms)
        self.params, self.seed, self.Ts = params, check_seed(seed), self.config.min_period_ms / 1000.0
        if faults is not None and not isinstance(faults, Faults):
            raise ValueError(f"faults must be a Faults, got {type(faults).__name__}")
        self.faults = faults or Faults()
        port = check_int("port", port, lo=0, hi=65535)
        try:
            self._sock = socket.create_server((host, port))
        except OSError as e:
            raise ValueError(f"cannot listen on {host}:{port}: {e}") from None
        self._sock.settimeout(0.05)
        self._stop = threading.Event()
        self._threads: list[threading.Thread] = []
        self._clients: list[socket.socket] = []
        self._lock = threading.Lock()
        self.connections: list[Connection] = []
        self._accepter: threading.Thread | None = None

    @property
    def address(self) -> tuple[str, int]:
        """(host, port) the server listens on."""
        return self._sock.getsockname()[:2]

    @property
    def url(self) -> str:
        """The pyserial URL of this server, ``socket://HOST:PORT``."""
        host, port = self.address
        return f"socket://{host}:{port}"

    def start(self) -> EmulatorServer:
        """Serve in a background thread (returns at once).

        Returns
        -------
        EmulatorServer
            self.
        """
        if self._accepter is None:
            self._accepter = threading.Thread(target=self.serve_forever, name="sma-lab-emulator", daemon=True)
            self._accepter.start()
        return self

    def serve_forever(self) -> None:
        """Accept connections until :meth:`stop` (or Ctrl-C in the calling thread).

        Returns
        -------
        None
        """
        while not self._stop.is_set():
            try:
                client, peer = self._sock.accept()
            except TimeoutError:
                continue
            except OSError:
                if self._stop.is_set():
                    return
                raise
            t = threading.Thread(target=self._serve, args=(client, f"{peer[0]}:{peer[1]}"),
                                 name=f"sma-lab-emulator {peer}", daemon=True)
            with self._lock:
                self._clients.append(client)
                self._threads.append(t)
            t.start()

    def stop(self) -> None:
        """Stop serving: every connection closed (its current off), the port released.

        Returns
        -------
        None
        """
        self._stop.set()
        with contextlib.suppress(OSError):
            self._sock.close()
        with self._lock:
            clients, threads = list(self._clients), list(self._threads)
        for c in clients:
            with contextlib.suppress(OSError):
                c.shutdown(socket.SHUT_RDWR)
        for t in threads:
            t.join(timeout=2.0)
        if self._accepter is not None and self._accepter is not threading.current_thread():
            self._accepter.join(timeout=2.0)

    def __enter__(self) -> EmulatorServer:
        return self.start()

    def __exit__(self, *exc) -> None:
        self.stop()

    # --- one connection -------------------------------------------------------------------------
    def _serve(self, client: socket.socket, peer: str) -> None:
        hw = RigHardware(self.params, self.seed, self.Ts)
        proto = BenchProtocol(self.config, hw)
        conn = Connection(peer, hw, proto)
        with self._lock:
            self.connections.append(conn)
        f = self.faults
        rng = np.random.default_rng(f.seed)
        wdt_s = self.config.watchdog_ms / 1000.0
        last_valid, seen_valid = time.monotonic(), proto.valid_requests
        buf = bytearray()
        client.settimeout(0.01)

        def send(line: str) -> None:
            data = line.encode("ascii")
            if f.drop_reply and rng.random() < f.drop_reply:
                conn.dropped["reply"] += 1
                return
            if f.garble_reply and rng.random() < f.garble_reply:
                data = _flip_bit(data, rng)
                conn.garbled["reply"] += 1
            if f.latency_s:
                time.sleep(f.latency_s)
            client.sendall(data + b"\n")
            conn.replies += 1

        try:
            send(proto.hello())
            while not self._stop.is_set():
                try:
                    data = client.recv(4096)
                except TimeoutError:
                    data = None
                if data == b"":
                    conn.closed = "the emulator stopped" if self._stop.is_set() else "the client disconnected"
                    break
                if data:
                    buf += data
                while b"\n" in buf:
                    i = buf.index(b"\n")
                    line = bytes(buf[:i])
                    del buf[:i + 1]
                    conn.requests += 1
                    if f.drop_request and rng.random() < f.drop_request:
                        conn.dropped["request"] += 1
                    else:
                        if f.garble_request and line and rng.random() < f.garble_request:
                            line = _flip_bit(line, rng)
                            conn.garbled["request"] += 1
                        hw.source = "request"
                        replies = proto.feed(line + b"\n")
                        hw.source = "emulator"
                        if proto.valid_requests != seen_valid:
                            seen_valid, last_valid = proto.valid_requests, time.monotonic()
                        for reply in replies:
                            send(reply)
                    if f.disconnect_after is not None and conn.requests >= f.disconnect_after:
                        conn.closed = f"fault: disconnected after {conn.requests} request lines"
                        raise _Disconnect
                if len(buf) > 4096:  # a client that sends no newlines: let the bench see an overlong line
                    hw.source = "request"
                    for reply in proto.feed(bytes(buf)):
                        send(reply)
                    hw.source = "emulator"
                    buf.clear()
                # the firmware's watchdog on the wall clock (the lockstep clock stands still between requests)
                if proto.setpoint_A > 0 and time.monotonic() - last_valid > wdt_s:
                    hw.source = "watchdog"
                    proto.trip_watchdog()
                    conn.wall_watchdog_trips += 1
            else:
                conn.closed = "the emulator stopped"
        except _Disconnect:
            pass
        except OSError as e:
            conn.closed = f"link error: {e}"
        finally:
            hw.source = "disconnect"
            hw.set_current(0.0)  # the client is gone: current off, as the firmware's watchdog would
            with contextlib.suppress(OSError):
                client.close()
            with self._lock:
                if client in self._clients:
                    self._clients.remove(client)


class _Disconnect(Exception):
    pass


def _flip_bit(data: bytes, rng: np.random.Generator) -> bytes:
    """One of the line's bits flipped (bits 0-6 of a random byte)."""
    if not data:
        return data
    b = bytearray(data)
    i = int(rng.integers(len(b)))
    b[i] ^= 1 << int(rng.integers(7))
    return bytes(b)


def parse_listen(text: str) -> tuple[str, int]:
    """HOST:PORT of ``--listen`` as (host, port).

    Parameters
    ----------
    text : str
        ``127.0.0.1:5000``, ``localhost:0`` (any free port), ``[::1]:5000``.

    Returns
    -------
    tuple
        (host, port).
    """
    host, sep, port = str(text).rpartition(":")
    host = host.strip("[]")
    if not sep or not host or not port.isdigit() or not 0 <= int(port) <= 65535:
        raise ValueError(f"--listen must be HOST:PORT with a port in 0..65535, got {text!r}")
    return host, int(port)
