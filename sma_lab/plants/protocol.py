"""The SMA bench line protocol, version 1 (docs/bench_protocol.md), in pure Python.

Both halves of the protocol live here:

- **the host side**: :func:`build_request` frames a request line with its CRC-8 and sequence
  number, :func:`parse_reply` checks a reply line and returns a small frozen dataclass
  (:class:`Hello`, :class:`Ident`, :class:`Sample`, :class:`Ack`, :class:`Status`), or raises a
  :class:`ProtocolError` subclass whose message quotes the line. :class:`ClientCodec` numbers
  requests and checks that each reply answers the request it was given; :func:`transact` adds the
  retry rule (resend the same line on silence or garbage; reads are idempotent per sequence
  number, so a retried READ never steps the bench twice).
- **the bench side**: :class:`BenchProtocol`, the bench's state machine over a
  :class:`BenchHardware`, lives in sma_lab.plants.protocol_bench and is re-exported here. It is the
  same machine as the firmware's ``firmware/sma_bench/protocol.c``; an emulator gives it a
  simulated bench; in lockstep (docs/bench_protocol.md, section 9, "Real time and lockstep
  emulation") the hardware advances its simulation by one period per new sample.

Wire units: temperature [degC] with 2 decimals, length [mm] with 3 decimals, current [A] with 3
decimals, bench time [ms]. The dataclasses use degC, m, A and ms.
"""

from __future__ import annotations

import enum
import math
import re
from collections.abc import Callable
from dataclasses import dataclass

PROTOCOL_VERSION = 1
BAUD_RATE = 115200
MAX_REQUEST_LENGTH = 64  # characters of a request line, '\n' and '\r' not counted
SEQ_MODULUS = 65536  # sequence numbers are 0 .. 65535
COMMANDS = ("ID?", "SET", "READ", "STAT", "RST", "OFF")
_U32 = 1 << 32


class Flag(enum.IntFlag):
    """The status flags of a sample (two hex digits on the wire).

    WATCHDOG, OVER_TEMPERATURE and EMERGENCY_OFF are latched until RST; the three sensor faults
    are live (they describe the latest reading). Bits a later firmware adds are kept as they are.
    """

    WATCHDOG = 0x01
    OVER_TEMPERATURE = 0x02
    EMERGENCY_OFF = 0x04
    TC_FAULT = 0x08
    LENGTH_FAULT = 0x10
    CURRENT_FAULT = 0x20


LATCHED_FLAGS = Flag.WATCHDOG | Flag.OVER_TEMPERATURE | Flag.EMERGENCY_OFF
SENSOR_FAULTS = Flag.TC_FAULT | Flag.LENGTH_FAULT | Flag.CURRENT_FAULT
BLOCKING_FAULTS = Flag.TC_FAULT | Flag.CURRENT_FAULT  # faults that keep the current off


class ErrorCode(enum.IntEnum):
    """The codes of an ``ERR <seq> <code> <NAME> <text>`` reply."""

    CHECKSUM = 1
    SYNTAX = 2
    UNKNOWN = 3
    RANGE = 4
    SEQ = 5
    LATCHED = 6
    FAULT = 7
    TOOLONG = 8


# --- exceptions ---------------------------------------------------------------------------------
class ProtocolError(ValueError):
    """A line that breaks the protocol; the message quotes the line.

    Parameters
    ----------
    message : str
        What is wrong.
    line : str or bytes or None
        The offending line (without its newline), quoted in the message.
    """

    def __init__(self, message: str, line: str | bytes | None = None):
        self.line = line
        super().__init__(message if line is None else f"{message}: {line!r}")


class ChecksumError(ProtocolError):
    """The line's CRC-8 is missing or does not match its body (the line was garbled)."""


class MalformedLineError(ProtocolError):
    """The line's checksum is right but its content is not a valid line of the protocol."""


class SequenceError(ProtocolError):
    """A reply that answers another request than the one expected (a stale or misrouted reply).

    Parameters
    ----------
    message : str
        What is wrong.
    line : str or bytes
        The reply line.
    expected : int
        The sequence number of the request waiting for its reply.
    got : int or None
        The sequence number the reply carries (None for ``-``).
    """

    def __init__(self, message: str, line, expected: int, got: int | None):
        self.expected, self.got = expected, got
        super().__init__(message, line)


class UnexpectedReplyError(ProtocolError):
    """A well-formed reply of the wrong kind (e.g. a HELLO: the bench restarted)."""


class UnsupportedVersionError(ProtocolError):
    """The bench speaks another protocol version than this codec."""


class NoReplyError(ProtocolError):
    """No valid reply after all retries (see :func:`transact`)."""


class ErrorReply(ProtocolError):
    """The bench answered ``ERR``: it refused or could not read the request.

    Parameters
    ----------
    line : str
        The ERR line.
    seq : int or None
        The request's sequence number, or None when the bench could not read it (``-``).
    code : int
        The error code (:class:`ErrorCode`).
    name : str
        The code's name as sent (``RANGE``, ``LATCHED``, ...).
    text : str
        The bench's explanation.
    """

    def __init__(self, line: str, seq: int | None, code: int, name: str, text: str):
        self.seq, self.code, self.name, self.text = seq, code, name, text
        super().__init__(f"bench error {code} {name} ({text})", line)


# --- framing ------------------------------------------------------------------------------------
def crc8(data: bytes | str) -> int:
    """CRC-8/SMBUS of a line's body: polynomial 0x07, initial value 0, no reflection, no final xor.

    Parameters
    ----------
    data : bytes or str
        The body (everything before the ``*``); a str is encoded as Latin-1.

    Returns
    -------
    int
        The checksum, 0 .. 255 (``crc8("123456789") == 0xF4``).
    """
    if isinstance(data, str):
        data = data.encode("latin-1")
    crc = 0
    for byte in data:
        crc ^= byte
        for _ in range(8):
            crc = ((crc << 1) ^ 0x07) & 0xFF if crc & 0x80 else (crc << 1) & 0xFF
    return crc


def frame(body: str) -> str:
    """A line's body with its checksum appended: ``body*CC`` (no newline).

    Parameters
    ----------
    body : str
        Printable ASCII without ``*``.

    Returns
    -------
    str
        ``body`` + ``*`` + two upper-case hex digits of :func:`crc8`.
    """
    if not isinstance(body, str) or not _PRINTABLE.fullmatch(body) or "*" in body:
        raise ValueError(f"a line body is printable ASCII without '*', got {body!r}")
    return f"{body}*{crc8(body):02X}"


def encode_line(line: str) -> bytes:
    """The bytes to send for a framed line: ASCII with a ``\\n``.

    Parameters
    ----------
    line : str
        A framed line (:func:`frame`, :func:`build_request`).

    Returns
    -------
    bytes
        ``line`` encoded as ASCII, newline-terminated.
    """
    return line.encode("ascii") + b"\n"


def unframe(line: str | bytes) -> str:
    """Check a line's checksum and return its body.

    Parameters
    ----------
    line : str or bytes
        A received line; a trailing ``\\n`` and a ``\\r`` before it are ignored.

    Returns
    -------
    str
        The body (the text before ``*``).

    Raises
    ------
    ChecksumError
        No ``*CC`` checksum (two upper-case hex digits), a malformed one, or one that does not match.
    MalformedLineError
        The checksum matches but the body holds characters outside printable ASCII.
    """
    raw = line if isinstance(line, bytes) else str(line).encode("latin-1", "replace")
    raw = raw.removesuffix(b"\n").removesuffix(b"\r")
    star = raw.find(b"*")
    if star < 0:
        raise ChecksumError("missing checksum", line)
    tail = raw[star + 1:]
    if len(tail) != 2 or not all(c in b"0123456789ABCDEF" for c in tail):
        raise ChecksumError("bad checksum field", line)
    body = raw[:star]
    if crc8(body) != int(tail, 16):
        raise ChecksumError(f"checksum {tail.decode()} does not match the body ({crc8(body):02X})",
                            line)
    if any(c < 0x20 or c > 0x7E for c in body):
        raise MalformedLineError("non-printable character", line)
    return body.decode("ascii")


# --- numbers ------------------------------------------------------------------------------------
_PRINTABLE = re.compile(r"[\x20-\x7e]*")
_SEQ_RE = re.compile(rb"0|[1-9][0-9]{0,4}")
_FIXED_RE = re.compile(rb"(-?)([0-9]{1,6})(?:\.([0-9]+))?")
_UINT_RE = re.compile(r"0|[1-9][0-9]{0,9}")


def _parse_seq(token: bytes) -> int | None:
    if _SEQ_RE.fullmatch(token) and int(token) < SEQ_MODULUS:
        return int(token)
    return None


def _parse_fixed(token: bytes, decimals: int) -> int | None:
    """sma_parse_fixed of protocol.c: -?d{1,6}(.d{1,decimals})? scaled by 10**decimals."""
    m = _FIXED_RE.fullmatch(token)
    if not m or (m.group(3) is not None and not 1 <= len(m.group(3)) <= decimals):
        return None
    frac = (m.group(3) or b"").decode()
    v = int(m.group(2)) * 10**decimals + int(frac.ljust(decimals, "0") or "0")
    return -v if m.group(1) else v


def _fmt_fixed(v: int | None, decimals: int) -> str:
    if v is None:
        return "nan"
    sign, a = ("-", -v) if v < 0 else ("", v)
    scale = 10**decimals
    return f"{sign}{a // scale}.{a % scale:0{decimals}d}"


def _to_fixed(x: float, scale: int) -> int | None:
    """x * scale rounded to an integer, None for NaN (a failed sensor)."""
    x = float(x)
    if math.isnan(x):
        return None
    if not math.isfinite(x):
        raise ValueError(f"a reading must be finite or NaN, got {x!r}")
    return int(round(x * scale))


def _from_fixed(v: int | None, scale: int) -> float:
    return math.nan if v is None else v / scale


def _wire_value(token: str, decimals: int, what: str, line: str) -> int | None:
    """A fixed-point field of a reply: exactly `decimals` fraction digits, or nan."""
    if token == "nan":
        return None
    if not re.fullmatch(rf"-?[0-9]{{1,6}}\.[0-9]{{{decimals}}}", token):  # as protocol.c parses
        raise MalformedLineError(f"bad {what} {token!r}", line)
    return _parse_fixed(token.encode(), decimals)


def _wire_uint(token: str, what: str, line: str) -> int:
    if not _UINT_RE.fullmatch(token) or int(token) >= _U32:
        raise MalformedLineError(f"bad {what} {token!r}", line)
    return int(token)


def _wire_seq(token: str, line: str, allow_dash: bool = False) -> int | None:
    if allow_dash and token == "-":
        return None
    seq = _parse_seq(token.encode())
    if seq is None:
        raise MalformedLineError(f"bad sequence number {token!r}", line)
    return seq


def next_seq(seq: int) -> int:
    """The sequence number after ``seq`` (they wrap from 65535 to 0).

    Parameters
    ----------
    seq : int
        A sequence number, 0 .. 65535.

    Returns
    -------
    int
        ``(seq + 1) % 65536``.
    """
    return (int(seq) + 1) % SEQ_MODULUS


# --- requests -----------------------------------------------------------------------------------
@dataclass(frozen=True)
class Request:
    """A parsed request line.

    Parameters
    ----------
    command : str
        One of :data:`COMMANDS`.
    seq : int
        Its sequence number, 0 .. 65535.
    current_A : float or None
        The requested current [A] for SET (a multiple of 1 mA), else None.
    """

    command: str
    seq: int
    current_A: float | None = None

    def line(self) -> str:
        """The framed line of this request (:func:`build_request`).

        Returns
        -------
        str
            The line without its newline.
        """
        return build_request(self.command, self.seq, self.current_A)


def build_request(command: str, seq: int, current_A: float | None = None) -> str:
    """A framed request line, e.g. ``build_request("SET", 7, 0.5) == "SET 7 0.500*CC"``.

    Parameters
    ----------
    command : str
        One of :data:`COMMANDS` (``ID?``, ``SET``, ``READ``, ``STAT``, ``RST``, ``OFF``).
    seq : int
        Sequence number, 0 .. 65535.
    current_A : float or None
        For SET only: the current [A], >= 0 (rounded to 1 mA; the bench refuses more than its
        I_max with an ERR reply).

    Returns
    -------
    str
        The line, without its newline (:func:`encode_line` adds it).
    """
    if command not in COMMANDS:
        raise ValueError(f"unknown command {command!r}; the commands are {', '.join(COMMANDS)}")
    if isinstance(seq, bool) or not isinstance(seq, int) or not 0 <= seq < SEQ_MODULUS:
        raise ValueError(f"seq must be an integer in 0 .. {SEQ_MODULUS - 1}, got {seq!r}")
    if command == "SET":
        if isinstance(current_A, bool) or not isinstance(current_A, (int, float)):
            raise ValueError(f"SET needs a current [A], got {current_A!r}")
        mA = _to_fixed(current_A, 1000)
        if mA is None or not 0 <= mA <= 999_999_999:
            raise ValueError(f"SET current must be a finite number in [0, 999999.999] A, got {current_A!r}")
        return frame(f"SET {seq} {_fmt_fixed(mA, 3)}")
    if current_A is not None:
        raise ValueError(f"{command} takes no current, got {current_A!r}")
    return frame(f"{command} {seq}")


# --- the bench's parser (shared by parse_request and BenchProtocol) ------------------------------
@dataclass(frozen=True)
class _Reject:
    seq: int | None
    code: ErrorCode
    text: str


@dataclass(frozen=True)
class _Parsed:
    command: str
    seq: int
    value_mA: int | None
    body: bytes


def _first_token_is_off(line: bytes) -> bool:
    end = len(line)
    for i, c in enumerate(line):
        if c in b" *":
            end = i
            break
    return line[:end] == b"OFF"


def _parse_line(line: bytes, overflow: bool) -> _Reject | _Parsed:
    """Validate one request line exactly as protocol.c's handle_line does, in the same order."""
    if overflow:
        return _Reject(None, ErrorCode.TOOLONG, "line longer than 64 characters")
    star = line.find(b"*")
    if star < 0:
        return _Reject(None, ErrorCode.CHECKSUM, "missing checksum")
    tail = line[star + 1:]
    if len(tail) != 2 or not all(c in b"0123456789ABCDEF" for c in tail):
        return _Reject(None, ErrorCode.CHECKSUM, "bad checksum field")
    body = line[:star]
    crc = crc8(body)
    if crc != int(tail, 16):
        return _Reject(None, ErrorCode.CHECKSUM, f"expected {crc:02X}")
    if any(c < 0x20 or c > 0x7E for c in body):
        return _Reject(None, ErrorCode.SYNTAX, "bad character")
    if not body or body.startswith(b" ") or body.endswith(b" ") or b"  " in body:
        return _Reject(None, ErrorCode.SYNTAX, "bad spacing")
    tokens = body.split(b" ")
    seq = _parse_seq(tokens[1]) if len(tokens) >= 2 else None
    if seq is None:
        return _Reject(None, ErrorCode.SYNTAX, "bad sequence number")
    command = tokens[0].decode("ascii")
    if command not in COMMANDS:
        return _Reject(seq, ErrorCode.UNKNOWN, "unknown command")
    if command == "OFF":
        return _Parsed("OFF", seq if len(tokens) == 2 else None, None, body)
    if len(tokens) != (3 if command == "SET" else 2):
        return _Reject(seq, ErrorCode.SYNTAX, "wrong number of arguments")
    value = None
    if command == "SET":
        value = _parse_fixed(tokens[2], 3)
        if value is None:
            return _Reject(seq, ErrorCode.SYNTAX, "bad number")
    return _Parsed(command, seq, value, body)


def parse_request(line: str | bytes) -> Request:
    """Parse and check a request line as the bench would.

    Parameters
    ----------
    line : str or bytes
        The line; a trailing ``\\n`` and a ``\\r`` before it are ignored.

    Returns
    -------
    Request
        The command, its sequence number and (SET) the current [A].

    Raises
    ------
    ChecksumError
        Missing, malformed or wrong checksum.
    MalformedLineError
        Too long, bad characters or spacing, bad sequence number, unknown command, wrong arguments.
        (A bare ``OFF``, which the bench obeys anyway, is no request here: a ChecksumError for the
        missing checksum, a MalformedLineError when it carries one.)
    """
    raw = line if isinstance(line, bytes) else str(line).encode("latin-1", "replace")
    raw = raw.removesuffix(b"\n").removesuffix(b"\r")
    got = _parse_line(raw[:MAX_REQUEST_LENGTH], len(raw) > MAX_REQUEST_LENGTH)
    if isinstance(got, _Reject):
        cls = ChecksumError if got.code == ErrorCode.CHECKSUM else MalformedLineError
        raise cls(f"{got.code.name.lower()}: {got.text}", line)
    if got.seq is None:
        raise MalformedLineError("OFF takes exactly one sequence number", line)
    return Request(got.command, got.seq, None if got.value_mA is None else got.value_mA / 1000)


# --- replies ------------------------------------------------------------------------------------
@dataclass(frozen=True)
class Hello:
    """The line a bench sends once after it starts (power-up or reboot).

    Parameters
    ----------
    model : str
        The bench's model name.
    firmware : str
        Its firmware version.
    protocol : int
        Its protocol version.
    """

    model: str
    firmware: str
    protocol: int


_IDENT_KEYS = ("model", "fw", "proto", "imax_A", "tmax_degC", "wdt_ms", "tmin_ms", "tres_degC",
               "lres_mm", "ires_A")


@dataclass(frozen=True)
class Ident:
    """The reply to ``ID?``: who the bench is and its limits.

    Parameters
    ----------
    seq : int
        The request's sequence number.
    model : str
        Model name.
    firmware : str
        Firmware version.
    protocol : int
        Protocol version (this codec speaks :data:`PROTOCOL_VERSION`).
    I_max_A : float
        Largest current a SET may request [A].
    T_max_degC : float
        Over-temperature cut-off [degC].
    watchdog_ms : int
        Current off after this long without a valid request [ms].
    min_period_ms : int
        Shortest sampling period at which every sample holds fresh readings [ms].
    T_resolution_degC : float
        Thermocouple resolution [degC].
    length_resolution_m : float
        Length resolution [m].
    current_resolution_A : float
        Current resolution [A].
    extra : tuple of (str, str)
        Keys a later firmware adds, in the order sent.
    """

    seq: int
    model: str
    firmware: str
    protocol: int
    I_max_A: float
    T_max_degC: float
    watchdog_ms: int
    min_period_ms: int
    T_resolution_degC: float
    length_resolution_m: float
    current_resolution_A: float
    extra: tuple = ()


@dataclass(frozen=True)
class Sample:
    """The reply to ``READ``: one sample of the instruments.

    Parameters
    ----------
    seq : int
        The request's sequence number.
    n : int
        Sample number since the last reset (0 for the first READ after RST or start-up).
    t_ms : int
        Bench time since the last reset [ms], modulo 2^32.
    T_degC : float
        Thermocouple temperature [degC] (NaN: thermocouple fault).
    length_m : float
        Spring length [m] (NaN: length sensor fault).
    current_A : float
        Current the supply delivered (RMS) [A] (NaN: current sensor fault).
    flags : Flag
        Status flags (:class:`Flag`).
    """

    seq: int
    n: int
    t_ms: int
    T_degC: float
    length_m: float
    current_A: float
    flags: Flag

    @property
    def t_s(self) -> float:
        """Bench time since the last reset [s]."""
        return self.t_ms / 1000.0

    @property
    def latched(self) -> Flag:
        """The latched trips among the flags (watchdog, over-temperature, emergency off)."""
        return self.flags & LATCHED_FLAGS


@dataclass(frozen=True)
class Ack:
    """The reply ``OK <seq> <command> [value]`` to SET, RST and OFF.

    Parameters
    ----------
    seq : int or None
        The request's sequence number (None: an OFF obeyed from a line the bench could not read).
    command : str
        ``SET``, ``RST`` or ``OFF``.
    current_A : float or None
        For SET: the new current setpoint [A].
    """

    seq: int | None
    command: str
    current_A: float | None = None


@dataclass(frozen=True)
class Status:
    """The reply to ``STAT``: the bench's state without taking a sample.

    Parameters
    ----------
    seq : int
        The request's sequence number.
    t_ms : int
        Bench time since the last reset [ms], modulo 2^32.
    setpoint_A : float
        Current setpoint [A] (0 after any trip).
    flags : Flag
        Status flags.
    """

    seq: int
    t_ms: int
    setpoint_A: float
    flags: Flag


Reply = Hello | Ident | Sample | Ack | Status
_EXPECTED = {"ID?": Ident, "SET": Ack, "READ": Sample, "STAT": Status, "RST": Ack, "OFF": Ack}


def _flags(token: str, line: str) -> Flag:
    if not re.fullmatch(r"[0-9A-F]{2}", token):
        raise MalformedLineError(f"bad flags {token!r}", line)
    return Flag(int(token, 16))


def _key_values(tokens: list[str], line: str) -> list[tuple[str, str]]:
    pairs = []
    for tok in tokens:
        key, sep, value = tok.partition("=")
        if not sep or not key or not value:
            raise MalformedLineError(f"expected key=value, got {tok!r}", line)
        pairs.append((key, value))
    return pairs


def _parse_ident(seq: int, tokens: list[str], line: str) -> Ident:
    pairs = _key_values(tokens, line)
    kv = dict(pairs)
    if len(kv) != len(pairs):
        raise MalformedLineError("a key appears twice", line)
    missing = [k for k in _IDENT_KEYS if k not in kv]
    if missing:
        raise MalformedLineError(f"ID reply lacks {', '.join(missing)}", line)
    proto = _wire_uint(kv["proto"], "protocol version", line)
    if proto != PROTOCOL_VERSION:
        raise UnsupportedVersionError(f"the bench speaks protocol {proto}, this codec {PROTOCOL_VERSION}",
                                      line)
    return Ident(
        seq=seq, model=kv["model"], firmware=kv["fw"], protocol=proto,
        I_max_A=_from_fixed(_wire_value(kv["imax_A"], 3, "I_max", line), 1000),
        T_max_degC=_from_fixed(_wire_value(kv["tmax_degC"], 2, "T_max", line), 100),
        watchdog_ms=_wire_uint(kv["wdt_ms"], "watchdog timeout", line),
        min_period_ms=_wire_uint(kv["tmin_ms"], "minimum period", line),
        T_resolution_degC=_from_fixed(_wire_value(kv["tres_degC"], 2, "temperature resolution", line), 100),
        length_resolution_m=_from_fixed(_wire_value(kv["lres_mm"], 3, "length resolution", line), 1_000_000),
        current_resolution_A=_from_fixed(_wire_value(kv["ires_A"], 3, "current resolution", line), 1000),
        extra=tuple((k, v) for k, v in pairs if k not in _IDENT_KEYS),
    )


def parse_reply(line: str | bytes, expect_seq: int | None = None) -> Reply:
    """Check a reply line and decode it.

    Parameters
    ----------
    line : str or bytes
        One line from the bench; a trailing ``\\n`` and a ``\\r`` before it are ignored.
    expect_seq : int or None
        When given, the sequence number the reply must carry (an OFF obeyed from an unreadable
        line answers ``-`` and is accepted for any).

    Returns
    -------
    Hello or Ident or Sample or Ack or Status
        The decoded reply (units: degC, m, A, ms).

    Raises
    ------
    ChecksumError
        The line was garbled in transit.
    MalformedLineError
        The checksum is right but the content is no valid reply.
    UnsupportedVersionError
        An ID reply of another protocol version.
    ErrorReply
        The bench answered ERR (its ``seq`` is None when the bench could not read the request).
    SequenceError
        ``expect_seq`` was given and the reply carries another sequence number.
    """
    body = unframe(line)
    text = body
    tokens = body.split(" ")
    if len(tokens) < 2 or any(t == "" for t in tokens):
        raise MalformedLineError("expected a reply kind and a sequence number", text)
    kind = tokens[0]
    if kind == "HELLO":
        kv = dict(_key_values(tokens[2:], text))
        if tokens[1] != "-" or not {"model", "fw", "proto"} <= kv.keys():
            raise MalformedLineError("bad HELLO line", text)
        return Hello(kv["model"], kv["fw"], _wire_uint(kv["proto"], "protocol version", text))
    if kind == "ERR":
        seq = _wire_seq(tokens[1], text, allow_dash=True)
        if len(tokens) < 4 or not _UINT_RE.fullmatch(tokens[2]):
            raise MalformedLineError("bad ERR line", text)
        err = ErrorReply(text, seq, int(tokens[2]), tokens[3], " ".join(tokens[4:]))
        if expect_seq is not None and seq is not None and seq != expect_seq:
            raise SequenceError(f"error reply for request {seq}, expected {expect_seq}", text,
                                expect_seq, seq)
        raise err
    if kind == "OK":
        seq = _wire_seq(tokens[1], text, allow_dash=True)
        if len(tokens) == 3 and tokens[2] in ("RST", "OFF") and (seq is not None or tokens[2] == "OFF"):
            reply = Ack(seq, tokens[2])
        elif len(tokens) == 4 and tokens[2] == "SET" and seq is not None:
            reply = Ack(seq, "SET", _from_fixed(_wire_value(tokens[3], 3, "current", text), 1000))
            if math.isnan(reply.current_A):
                raise MalformedLineError("SET acknowledged without a number", text)
        else:
            raise MalformedLineError("bad OK line", text)
    elif kind == "S":
        if len(tokens) != 8:
            raise MalformedLineError("a sample has 8 fields", text)
        reply = Sample(
            seq=_wire_seq(tokens[1], text), n=_wire_uint(tokens[2], "sample number", text),
            t_ms=_wire_uint(tokens[3], "bench time", text),
            T_degC=_from_fixed(_wire_value(tokens[4], 2, "temperature", text), 100),
            length_m=_from_fixed(_wire_value(tokens[5], 3, "length", text), 1_000_000),
            current_A=_from_fixed(_wire_value(tokens[6], 3, "current", text), 1000),
            flags=_flags(tokens[7], text))
    elif kind == "ST":
        if len(tokens) != 5:
            raise MalformedLineError("a status has 5 fields", text)
        setpoint = _wire_value(tokens[3], 3, "setpoint", text)
        if setpoint is None:
            raise MalformedLineError("status without a setpoint", text)
        reply = Status(seq=_wire_seq(tokens[1], text), t_ms=_wire_uint(tokens[2], "bench time", text),
                       setpoint_A=setpoint / 1000, flags=_flags(tokens[4], text))
    elif kind == "ID":
        reply = _parse_ident(_wire_seq(tokens[1], text), tokens[2:], text)
    else:
        raise MalformedLineError(f"unknown reply kind {kind!r}", text)
    if expect_seq is not None and reply.seq is not None and reply.seq != expect_seq:
        raise SequenceError(f"reply for request {reply.seq}, expected {expect_seq}", text, expect_seq,
                            reply.seq)
    return reply


def format_reply(reply: Reply) -> str:
    """The framed line of a reply (what a bench sends; the inverse of :func:`parse_reply`).

    Parameters
    ----------
    reply : Hello or Ident or Sample or Ack or Status
        The reply. Values are rounded to the wire's resolution (0.01 degC, 1 um, 1 mA).

    Returns
    -------
    str
        The line without its newline.
    """
    def seq_text(seq):
        return "-" if seq is None else str(seq)

    if isinstance(reply, Hello):
        return frame(f"HELLO - model={reply.model} fw={reply.firmware} proto={reply.protocol}")
    if isinstance(reply, Ident):
        body = (f"ID {reply.seq} model={reply.model} fw={reply.firmware} proto={reply.protocol} "
                f"imax_A={_fmt_fixed(_to_fixed(reply.I_max_A, 1000), 3)} "
                f"tmax_degC={_fmt_fixed(_to_fixed(reply.T_max_degC, 100), 2)} "
                f"wdt_ms={reply.watchdog_ms} tmin_ms={reply.min_period_ms} "
                f"tres_degC={_fmt_fixed(_to_fixed(reply.T_resolution_degC, 100), 2)} "
                f"lres_mm={_fmt_fixed(_to_fixed(reply.length_resolution_m, 1_000_000), 3)} "
                f"ires_A={_fmt_fixed(_to_fixed(reply.current_resolution_A, 1000), 3)}")
        return frame(body + "".join(f" {k}={v}" for k, v in reply.extra))
    if isinstance(reply, Sample):
        return frame(f"S {reply.seq} {reply.n} {reply.t_ms} {_fmt_fixed(_to_fixed(reply.T_degC, 100), 2)} "
                     f"{_fmt_fixed(_to_fixed(reply.length_m, 1_000_000), 3)} "
                     f"{_fmt_fixed(_to_fixed(reply.current_A, 1000), 3)} {int(reply.flags):02X}")
    if isinstance(reply, Status):
        return frame(f"ST {reply.seq} {reply.t_ms} {_fmt_fixed(_to_fixed(reply.setpoint_A, 1000), 3)} "
                     f"{int(reply.flags):02X}")
    if isinstance(reply, Ack):
        if reply.command == "SET":
            return frame(f"OK {seq_text(reply.seq)} SET {_fmt_fixed(_to_fixed(reply.current_A, 1000), 3)}")
        return frame(f"OK {seq_text(reply.seq)} {reply.command}")
    raise TypeError(f"not a reply: {reply!r}")


def format_error(seq: int | None, code: ErrorCode, text: str) -> str:
    """The framed ``ERR <seq|-> <code> <NAME> <text>`` line.

    Parameters
    ----------
    seq : int or None
        The request's sequence number, None when it could not be read.
    code : ErrorCode
        The error code.
    text : str
        The explanation (printable ASCII).

    Returns
    -------
    str
        The line without its newline.
    """
    code = ErrorCode(code)
    return frame(f"ERR {'-' if seq is None else seq} {int(code)} {code.name} {text}")


# --- the client side ----------------------------------------------------------------------------
@dataclass(frozen=True)
class PendingRequest:
    """A request sent (or about to be), waiting for its reply.

    Parameters
    ----------
    command : str
        One of :data:`COMMANDS`.
    seq : int
        Its sequence number.
    line : str
        The framed line (without newline); resend exactly this line to retry.
    """

    command: str
    seq: int
    line: str


class ClientCodec:
    """The host's half: numbers requests and checks that each reply answers its request.

    Parameters
    ----------
    first_seq : int
        The first sequence number to use, 0 .. 65535.
    """

    def __init__(self, first_seq: int = 0):
        if isinstance(first_seq, bool) or not isinstance(first_seq, int) or not 0 <= first_seq < SEQ_MODULUS:
            raise ValueError(f"first_seq must be an integer in 0 .. {SEQ_MODULUS - 1}, got {first_seq!r}")
        self._seq = first_seq

    @property
    def next_seq(self) -> int:
        """The sequence number the next request will carry."""
        return self._seq

    def request(self, command: str, current_A: float | None = None) -> PendingRequest:
        """Build the next request (and consume its sequence number).

        Parameters
        ----------
        command : str
            One of :data:`COMMANDS`.
        current_A : float or None
            For SET: the current [A].

        Returns
        -------
        PendingRequest
            The request with its line.
        """
        line = build_request(command, self._seq, current_A)
        pending = PendingRequest(command, self._seq, line)
        self._seq = next_seq(self._seq)
        return pending

    def decode(self, pending: PendingRequest, line: str | bytes) -> Reply:
        """Decode the reply to ``pending`` and check it answers that request.

        Parameters
        ----------
        pending : PendingRequest
            The request waiting for its reply.
        line : str or bytes
            A line received from the bench.

        Returns
        -------
        Ident or Sample or Ack or Status
            The reply, of the kind the command asks for.

        Raises
        ------
        ChecksumError, MalformedLineError
            A garbled reply.
        SequenceError
            A reply to another request (stale).
        ErrorReply
            The bench refused the request, or could not read it (``seq`` None).
        UnexpectedReplyError
            A reply of the wrong kind; a HELLO means the bench restarted.
        UnsupportedVersionError
            An ID reply of another protocol version.
        """
        reply = parse_reply(line, expect_seq=pending.seq)
        if isinstance(reply, Hello):
            raise UnexpectedReplyError("the bench restarted (HELLO) while a request was pending", line)
        want = _EXPECTED[pending.command]
        if not isinstance(reply, want) or (isinstance(reply, Ack) and reply.command != pending.command):
            raise UnexpectedReplyError(f"{pending.command} answered by a {type(reply).__name__}", line)
        return reply


def transact(send: Callable[[bytes], object], receive: Callable[[], str | bytes | None],
             codec: ClientCodec, pending: PendingRequest, retries: int = 3) -> Reply:
    """Send a request and return its reply, resending the same line when it is lost or garbled.

    The retry rule of docs/bench_protocol.md: on silence (``receive`` returns None), a garbled
    reply, or an ``ERR -`` (the bench could not read the request), send the *same* line again; a
    reply to an older request is skipped. The bench answers a repeated request from its replay
    memory, so a retried READ returns the same sample and a retried SET is not applied twice.

    Parameters
    ----------
    send : callable
        ``send(data: bytes)`` writes one request line (newline included).
    receive : callable
        ``receive()`` returns the next line from the bench, or None after its timeout.
    codec : ClientCodec
        The codec that made ``pending``.
    pending : PendingRequest
        The request.
    retries : int
        How many times the line may be resent (>= 0).

    Returns
    -------
    Ident or Sample or Ack or Status
        The reply.

    Raises
    ------
    NoReplyError
        No valid reply after ``retries`` resends.
    ErrorReply
        The bench refused the request (its ERR carries our sequence number).
    UnexpectedReplyError
        The bench restarted, or answered with the wrong kind of reply.
    SequenceError
        Only replies to other requests came back, 8 x (retries + 1) of them.
    UnsupportedVersionError
        The bench speaks another protocol version.
    ValueError
        retries is not an integer >= 0.
    """
    if isinstance(retries, bool) or not isinstance(retries, int) or retries < 0:
        raise ValueError(f"retries must be an integer >= 0, got {retries!r}")
    data = encode_line(pending.line)
    send(data)
    resends, skipped, last = 0, 0, None
    while True:
        line = receive()
        retry = False
        if line is None:
            retry = True
        else:
            last = line
            try:
                return codec.decode(pending, line)
            except SequenceError:
                skipped += 1  # a late reply to an earlier request
                if skipped > 8 * (retries + 1):
                    raise
                continue
            except (ChecksumError, MalformedLineError):
                retry = True
            except ErrorReply as err:
                if err.seq is not None:
                    raise
                retry = True  # the bench could not read our line: it was garbled on the way
        if retry:
            if resends >= retries:
                raise NoReplyError(f"no valid reply to {pending.line!r} after {retries} resends; last line",
                                   last)
            resends += 1
            send(data)


# --- the bench side: sma_lab.plants.protocol_bench (re-exported here) -------------------------
def _main(argv: list[str] | None = None) -> int:
    """``python -m sma_lab.plants.protocol "SET 1 0.500"``: print lines with their checksums."""
    import sys

    bodies = sys.argv[1:] if argv is None else argv
    if not bodies:
        print('usage: python -m sma_lab.plants.protocol "ID? 1" ["SET 2 0.500" ...]', file=sys.stderr)
        return 2
    for body in bodies:
        print(frame(body))
    return 0


_BENCH_SIDE = ("BenchConfig", "BenchHardware", "BenchProtocol", "SensorValues")


def __getattr__(name: str):
    """The bench side's names, from sma_lab.plants.protocol_bench (imported on first use: it
    imports this module)."""
    if name in _BENCH_SIDE:
        from . import protocol_bench

        return getattr(protocol_bench, name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")

if __name__ == "__main__":
    raise SystemExit(_main())
