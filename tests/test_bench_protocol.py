"""sma_lab.plants.protocol: framing, requests and replies, the client's retry rule, the Python bench,
and the same transcripts through the Python bench and the firmware's C protocol byte for byte."""

from __future__ import annotations

import math
import random
from collections import deque

import pytest
from firmware_support import (
    FIRMWARE,
    build_host_driver,
    host_compiler,
    run_c_transcript,
    run_python_transcript,
)
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from sma_lab.plants import protocol as P
from sma_lab.plants.protocol import (
    Ack,
    BenchConfig,
    BenchProtocol,
    ChecksumError,
    ClientCodec,
    ErrorReply,
    Flag,
    Hello,
    MalformedLineError,
    NoReplyError,
    ProtocolError,
    Sample,
    SensorValues,
    SequenceError,
    Status,
    UnexpectedReplyError,
    UnsupportedVersionError,
    build_request,
    crc8,
    format_error,
    format_reply,
    frame,
    parse_reply,
    parse_request,
    transact,
    unframe,
)

NAN = float("nan")


# --- framing ------------------------------------------------------------------------------------
def test_crc8_is_crc8_smbus():
    assert crc8(b"123456789") == 0xF4  # the catalogued check value of CRC-8/SMBUS
    assert crc8("") == 0
    assert frame("READ 1") == f"READ 1*{crc8('READ 1'):02X}"


def test_unframe_checks_the_checksum_and_names_the_line():
    line = frame("ST 3 0 0.000 00")
    assert unframe(line + "\n") == "ST 3 0 0.000 00"
    bad = line[:-2] + ("00" if line[-2:] != "00" else "01")
    with pytest.raises(ChecksumError, match=r"does not match.*ST 3 0"):
        unframe(bad)
    with pytest.raises(ChecksumError, match="missing checksum"):
        unframe("ST 3 0 0.000 00")
    with pytest.raises(ChecksumError, match="bad checksum field"):
        unframe("ST 3*1")
    with pytest.raises(ValueError, match="printable"):
        frame("A*B")


def test_checksum_digits_are_upper_case():
    line = frame("OK 2 RST")
    assert parse_reply(line) == Ack(2, "RST")
    with pytest.raises(ChecksumError, match="bad checksum field"):
        parse_reply(line[:-2] + "ab")


# --- requests -----------------------------------------------------------------------------------
def test_build_request_formats():
    assert build_request("SET", 7, 0.5) == frame("SET 7 0.500")
    assert build_request("SET", 7, 1) == frame("SET 7 1.000")
    assert build_request("SET", 7, -0.0) == frame("SET 7 0.000")
    assert build_request("ID?", 0) == frame("ID? 0")
    assert build_request("READ", 65535) == frame("READ 65535")
    for bad in [("FOO", 1, None), ("READ", 65536, None), ("READ", -1, None), ("READ", True, None),
                ("SET", 1, None), ("SET", 1, -0.1), ("SET", 1, math.nan), ("READ", 1, 0.5)]:
        with pytest.raises(ValueError):
            build_request(*bad)


def test_parse_request_as_the_bench_does():
    assert parse_request(build_request("SET", 9, 0.25)) == P.Request("SET", 9, 0.25)
    assert parse_request(frame("OFF 4") + "\r\n") == P.Request("OFF", 4)
    with pytest.raises(ChecksumError, match="expected"):
        parse_request("READ 1*00")
    with pytest.raises(MalformedLineError, match="unknown command"):
        parse_request(frame("JUMP 1"))
    with pytest.raises(MalformedLineError, match="bad number"):
        parse_request(frame("SET 1 0.5000"))
    with pytest.raises(MalformedLineError, match="longer than 64"):
        parse_request("A" * 65)


# --- replies ------------------------------------------------------------------------------------
IDENT_LINE = frame("ID 1 model=SMA-BENCH-UNO fw=1.0.0 proto=1 imax_A=1.200 tmax_degC=120.00 wdt_ms=1000 "
                   "tmin_ms=100 tres_degC=0.25 lres_mm=0.001 ires_A=0.001")


def test_parse_ident():
    ident = parse_reply(IDENT_LINE, expect_seq=1)
    assert ident == BenchConfig().ident(1)
    assert (ident.I_max_A, ident.T_max_degC) == (1.2, 120.0)
    assert (ident.watchdog_ms, ident.min_period_ms) == (1000, 100)
    assert ident.length_resolution_m == pytest.approx(1e-6)
    newer = frame(unframe(IDENT_LINE) + " tstd_degC=0.20")
    assert parse_reply(newer).extra == (("tstd_degC", "0.20"),)
    assert format_reply(parse_reply(newer)) == newer
    with pytest.raises(UnsupportedVersionError, match="protocol 2"):
        parse_reply(frame(unframe(IDENT_LINE).replace("proto=1", "proto=2")))
    with pytest.raises(MalformedLineError, match="lacks wdt_ms"):
        parse_reply(frame(unframe(IDENT_LINE).replace(" wdt_ms=1000", "")))


def test_parse_sample_status_ack_hello():
    s = parse_reply(frame("S 5 3 300 -10.50 nan 0.750 12"), expect_seq=5)
    assert isinstance(s, Sample) and (s.seq, s.n, s.t_ms, s.T_degC, s.current_A) == (5, 3, 300, -10.5, 0.75)
    assert math.isnan(s.length_m) and s.flags == Flag.OVER_TEMPERATURE | Flag.LENGTH_FAULT
    assert s.latched == Flag.OVER_TEMPERATURE and s.t_s == 0.3
    assert parse_reply(frame("S 5 3 300 21.25 45.321 0.000 00")).length_m == pytest.approx(0.045321)
    assert parse_reply(frame("ST 2 11000 0.500 01")) == Status(2, 11000, 0.5, Flag.WATCHDOG)
    assert parse_reply(frame("OK 4 SET 0.750")) == Ack(4, "SET", 0.75)
    assert parse_reply(frame("OK - OFF")) == Ack(None, "OFF")
    assert parse_reply(frame("HELLO - model=X fw=1 proto=1")) == Hello("X", "1", 1)
    assert parse_reply(frame("S 1 0 0 20.00 45.000 0.000 80")).flags == 0x80  # a newer flag bit is kept


def test_error_reply_raises_with_code_and_text():
    with pytest.raises(ErrorReply) as info:
        parse_reply(frame("ERR 7 4 RANGE current 1.600 A above I_max 1.200 A"), expect_seq=7)
    e = info.value
    assert (e.seq, e.code, e.name, e.text) == (7, 4, "RANGE", "current 1.600 A above I_max 1.200 A")
    assert "ERR 7 4 RANGE" in str(e)
    with pytest.raises(ErrorReply) as info:
        parse_reply(format_error(None, P.ErrorCode.CHECKSUM, "expected 3C"), expect_seq=7)
    assert info.value.seq is None
    with pytest.raises(SequenceError):
        parse_reply(frame("ERR 6 6 LATCHED flags 01; send RST"), expect_seq=7)


@pytest.mark.parametrize("body, match", [
    ("S 5 3 300 21.2 45.321 0.000 00", "bad temperature"),
    ("S 5 3 300 21.25 45.321 0.000 0", "bad flags"),
    ("S 5 3 300 21.25 45.321 0.000", "8 fields"),
    ("S 05 3 300 21.25 45.321 0.000 00", "bad sequence number"),
    ("S 5 3 4294967296 21.25 45.321 0.000 00", "bad bench time"),
    ("OK - RST", "bad OK line"),
    ("YO 1", "unknown reply kind"),
    ("ST 1 0 nan 00", "without a setpoint"),
    ("S 5  3", "reply kind"),
    ("S 1 0 3 21.25 1234567.000 0.000 00", "bad length"),  # 7 digits: the firmware's parser takes 6
])
def test_malformed_replies_name_the_line(body, match):
    with pytest.raises(MalformedLineError, match=match) as info:
        parse_reply(frame(body))
    assert body in str(info.value)


def test_sequence_mismatch():
    with pytest.raises(SequenceError) as info:
        parse_reply(frame("OK 4 RST"), expect_seq=5)
    assert (info.value.expected, info.value.got) == (5, 4)


def test_client_codec_numbers_and_checks_kinds():
    codec = ClientCodec(first_seq=65535)
    p = codec.request("READ")
    assert p.seq == 65535 and codec.next_seq == 0 and p.line == frame("READ 65535")
    with pytest.raises(UnexpectedReplyError, match="READ answered by a Status"):
        codec.decode(p, frame("ST 65535 0 0.000 00"))
    with pytest.raises(UnexpectedReplyError, match="restarted"):
        codec.decode(p, frame("HELLO - model=X fw=1 proto=1"))
    off = codec.request("OFF")
    assert codec.decode(off, frame("OK - OFF")) == Ack(None, "OFF")


def test_module_frames_lines_from_the_command_line(capsys):
    assert P._main(["SET 1 0.500", "ID? 2"]) == 0
    assert capsys.readouterr().out.splitlines() == [frame("SET 1 0.500"), frame("ID? 2")]


# --- the Python bench ---------------------------------------------------------------------------
class Hardware:
    """A bench with settable readings and clock, recording what the protocol does to it."""

    def __init__(self):
        self.clock, self.current_A, self.calls, self.reads, self.resets = 0, 0.0, [], 0, 0
        self.values = SensorValues(20.0, 0.045, 0.0)

    def set_current(self, current_A):
        self.current_A = current_A
        self.calls.append(current_A)

    def read_sensors(self, n):
        self.reads += 1
        v = self.values
        return SensorValues(v.T_degC, v.length_m, self.current_A if not math.isnan(v.current_A) else NAN)

    def now_ms(self):
        return self.clock

    def on_reset(self):
        self.resets += 1


@pytest.fixture
def rig():
    hw = Hardware()
    return hw, BenchProtocol(BenchConfig(), hw)


def ask(bench, body):
    return unframe(bench.handle_line(frame(body)))


def test_bench_starts_with_current_off(rig):
    hw, bench = rig
    assert hw.calls == [0.0] and bench.flags == 0
    assert parse_reply(bench.hello()) == Hello("SMA-BENCH-UNO", "1.0.0", 1)
    assert parse_reply(bench.handle_line(frame("ID? 1"))) == BenchConfig().ident(1)


def test_bench_refuses_current_above_i_max(rig):
    hw, bench = rig
    assert ask(bench, "SET 1 0.750") == "OK 1 SET 0.750"
    assert ask(bench, "SET 2 1.201") == "ERR 2 4 RANGE current 1.201 A above I_max 1.200 A"
    assert hw.current_A == 0.75 and bench.setpoint_A == 0.75
    assert ask(bench, "SET 3 -0.100") == "ERR 3 4 RANGE current below 0 A"
    assert ask(bench, "SET 4 1.2") == "OK 4 SET 1.200"


def test_bench_reads_are_idempotent_per_seq(rig):
    hw, bench = rig
    first = bench.handle_line(frame("READ 10"))
    hw.values = SensorValues(99.0, 0.05, 0.0)
    assert bench.handle_line(frame("READ 10")) == first and hw.reads == 1
    second = parse_reply(bench.handle_line(frame("READ 11")))
    assert (second.n, second.T_degC, hw.reads) == (1, 99.0, 2)
    assert ask(bench, "STAT 11") == "ERR 11 5 SEQ sequence number reused by a different request"
    assert parse_reply(bench.handle_line(frame("READ 11"))) == second


def test_bench_watchdog(rig):
    hw, bench = rig
    hw.clock = 5000
    bench.tick()
    assert bench.flags == 0  # not armed while the current is off
    ask(bench, "SET 1 0.500")
    hw.clock = 6000
    bench.tick()
    assert hw.current_A == 0.5
    bench.handle_line("garbage")  # an invalid line does not feed the watchdog
    hw.clock = 6001
    bench.tick()
    assert hw.current_A == 0.0 and bench.flags == Flag.WATCHDOG
    assert ask(bench, "SET 2 0.500") == "ERR 2 6 LATCHED flags 01; send RST"
    assert ask(bench, "SET 3 0") == "OK 3 SET 0.000"
    assert ask(bench, "RST 4") == "OK 4 RST" and bench.flags == 0 and hw.resets == 1


def test_bench_over_temperature_latches_until_reset_when_cool(rig):
    hw, bench = rig
    ask(bench, "SET 1 1.000")
    bench.monitor(SensorValues(120.0, 0.045, 1.0))
    assert hw.current_A == 1.0  # T = T_max does not trip
    bench.monitor(SensorValues(120.01, 0.045, 1.0))
    assert hw.current_A == 0.0 and bench.flags == Flag.OVER_TEMPERATURE
    assert ask(bench, "RST 2") == "OK 2 RST" and bench.flags == Flag.OVER_TEMPERATURE  # still hot
    bench.monitor(SensorValues(60.0, 0.045, 0.0))
    assert bench.flags == Flag.OVER_TEMPERATURE
    ask(bench, "RST 3")
    assert bench.flags == 0


def test_bench_off_in_any_form_and_sensor_faults(rig):
    hw, bench = rig
    ask(bench, "SET 1 0.500")
    assert bench.handle_line("OFF") == frame("OK - OFF") and hw.current_A == 0.0
    assert bench.flags == Flag.EMERGENCY_OFF
    ask(bench, "RST 2")
    ask(bench, "SET 3 0.500")
    bench.monitor(SensorValues(NAN, 0.045, 0.5))
    assert hw.current_A == 0.0 and bench.flags == Flag.TC_FAULT
    assert ask(bench, "SET 4 0.500") == "ERR 4 7 FAULT flags 08; current stays off"
    bench.monitor(SensorValues(20.0, NAN, 0.0))
    assert ask(bench, "SET 5 0.500") == "OK 5 SET 0.500" and bench.flags == Flag.LENGTH_FAULT


def test_bench_rejects_bad_hardware_and_config():
    with pytest.raises(ValueError, match="set_current"):
        BenchProtocol(BenchConfig(), object())
    with pytest.raises(ValueError, match="model"):
        BenchConfig(model="two words")
    with pytest.raises(ValueError, match="watchdog_ms"):
        BenchConfig(watchdog_ms=0)


# --- properties ---------------------------------------------------------------------------------
bodies = st.text(alphabet=st.characters(min_codepoint=0x20, max_codepoint=0x7E, blacklist_characters="*"),
                 max_size=80)
valid_requests = st.one_of(
    st.builds(lambda c, s: build_request(c, s), st.sampled_from(["ID?", "READ", "STAT", "RST", "OFF"]),
              st.integers(0, 65535)),
    st.builds(lambda s, mA: build_request("SET", s, mA / 1000), st.integers(0, 65535), st.integers(0, 2000)),
)


@given(bodies)
def test_frame_round_trip(body):
    assert unframe(frame(body) + "\n") == body


@given(bodies, st.data())
def test_any_single_bit_flip_is_detected(body, data):
    line = bytearray((frame(body) + "\n").encode())
    i = data.draw(st.integers(0, len(line) - 2))  # not the newline itself
    line[i] ^= 1 << data.draw(st.integers(0, 7))
    with pytest.raises(ProtocolError):
        unframe(bytes(line))


@given(bodies, st.data())
def test_any_single_byte_substitution_is_detected(body, data):
    line = bytearray(frame(body).encode())
    i = data.draw(st.integers(0, len(line) - 1))
    line[i] = data.draw(st.integers(0, 255).filter(lambda b: b != line[i]))
    with pytest.raises(ProtocolError):
        unframe(bytes(line))


@given(st.binary(max_size=120))
def test_garbage_raises_only_protocol_errors(data):
    for line in (data, data.decode("latin-1")):
        try:
            parse_reply(line)
        except ProtocolError:
            pass
        try:
            parse_request(line)
        except ProtocolError:
            pass


samples = st.builds(
    lambda seq, n, t, T, L, I, f: Sample(seq, n, t, NAN if T is None else T / 100,
                                         NAN if L is None else L / 1e6,
                                         NAN if I is None else I / 1000, Flag(f)),
    st.integers(0, 65535), st.integers(0, 2**32 - 1), st.integers(0, 2**32 - 1),
    st.none() | st.integers(-27_000, 180_000), st.none() | st.integers(-10**6, 10**7),
    st.none() | st.integers(0, 10**6), st.integers(0, 255))


def _same(a: float, b: float) -> bool:
    return (math.isnan(a) and math.isnan(b)) or a == pytest.approx(b, abs=1e-12)


@given(samples)
def test_sample_round_trip(s):
    line = format_reply(s)
    back = parse_reply(line, expect_seq=s.seq)
    assert (back.seq, back.n, back.t_ms, back.flags) == (s.seq, s.n, s.t_ms, s.flags)
    assert _same(back.T_degC, s.T_degC) and _same(back.length_m, s.length_m)
    assert _same(back.current_A, s.current_A)
    assert format_reply(back) == line


@given(st.sampled_from(["ID?", "SET", "READ", "STAT", "RST", "OFF"]), st.integers(0, 65535),
       st.integers(0, 999_999))
def test_request_round_trip(command, seq, mA):
    current = mA / 1000 if command == "SET" else None
    req = parse_request(build_request(command, seq, current))
    assert req == P.Request(command, seq, current)
    assert req.line() == build_request(command, seq, current)


@given(st.lists(st.binary(max_size=90), max_size=6))
@settings(max_examples=200)
def test_bench_answers_garbage_with_framed_lines_and_never_turns_on(chunks):
    hw = Hardware()
    bench = BenchProtocol(BenchConfig(), hw)
    for chunk in chunks:
        for reply in bench.feed(chunk + b"\n"):
            assert len(reply) < P.MAX_REQUEST_LENGTH * 3 and unframe(reply)
            try:
                r = parse_reply(reply)
                assert isinstance(r, Ack) and r.command == "OFF"
            except ErrorReply:
                pass
    assert all(c == 0 for c in hw.calls) and hw.reads == 0


@given(valid_requests, st.data())
@settings(max_examples=300)
def test_a_bit_flipped_request_is_never_executed(line, data):
    hw = Hardware()
    bench = BenchProtocol(BenchConfig(), hw)
    hw.set_current(0.5)  # the supply on (behind the protocol's back), so that an obeyed OFF shows
    raw = bytearray(line.encode())
    i = data.draw(st.integers(0, len(raw) - 1))
    raw[i] ^= 1 << data.draw(st.integers(0, 7))
    replies = bench.feed(bytes(raw) + b"\n")
    if P._first_token_is_off(bytes(raw)):
        assert hw.current_A == 0.0  # still an OFF after the flip: garbled or not, it is obeyed
        return
    assert hw.calls == [0.0, 0.5] and hw.reads == 0 and hw.resets == 0 and hw.current_A == 0.5
    for reply in replies:
        with pytest.raises(ErrorReply) as info:
            parse_reply(reply)
        assert info.value.seq is None


# --- the client's retry rule over a lossy link --------------------------------------------------
class LockstepBench:
    """A minimal lockstep emulator: one period of Ts = 100 ms per new sample, first-order heating."""

    def __init__(self):
        self.k, self.T, self.current_A, self.reads, self.on_calls = 0, 20.0, 0.0, 0, 0

    def set_current(self, current_A):
        self.current_A = current_A
        self.on_calls += current_A > 0

    def read_sensors(self, n):
        self.reads += 1
        if n > 0:
            self.k += 1
            self.T += 0.1 * (20.0 + 80.0 * self.current_A**2 - self.T)
        return SensorValues(round(self.T, 2), 0.045 - 1e-4 * (self.T - 20.0), self.current_A)

    def now_ms(self):
        return 100 * self.k

    def on_reset(self):
        self.k, self.T = 0, 20.0


class LossyLink:
    """Host <-> bench: each line is dropped, or has one bit flipped, with the given probabilities."""

    def __init__(self, bench, seed, p_drop, p_flip):
        self.bench, self.rng, self.p_drop, self.p_flip = bench, random.Random(seed), p_drop, p_flip
        self.inbox = deque()
        self.lost = 0

    def _mangle(self, line: bytes) -> bytes | None:
        r = self.rng.random()
        if r < self.p_drop:
            self.lost += 1
            return None
        if r < self.p_drop + self.p_flip:
            self.lost += 1
            b = bytearray(line)
            b[self.rng.randrange(len(b))] ^= 1 << self.rng.randrange(8)
            return bytes(b)
        return line

    def send(self, data: bytes):
        line = self._mangle(data[:-1])
        if line is None:
            return
        for reply in self.bench.feed(line + b"\n"):
            got = self._mangle(reply.encode())
            if got is not None:
                self.inbox.extend(got.split(b"\n"))

    def receive(self):
        return self.inbox.popleft() if self.inbox else None


def run_steps(link, steps=40):
    codec = ClientCodec(first_seq=65500)  # wraps through 0 on the way
    transact(link.send, link.receive, codec, codec.request("RST"), retries=30)
    samples = [transact(link.send, link.receive, codec, codec.request("READ"), retries=30)]
    for k in range(steps):
        transact(link.send, link.receive, codec, codec.request("SET", 0.8 if k < 20 else 0.0), retries=30)
        samples.append(transact(link.send, link.receive, codec, codec.request("READ"), retries=30))
    return samples


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_retries_over_a_lossy_link_step_the_bench_exactly_once_per_sample(seed):
    clean_hw = LockstepBench()
    clean = run_steps(LossyLink(BenchProtocol(BenchConfig(), clean_hw), seed, 0.0, 0.0))
    hw = LockstepBench()
    link = LossyLink(BenchProtocol(BenchConfig(), hw), seed, 0.15, 0.15)
    lossy = run_steps(link)
    assert link.lost > 20  # the link did lose and garble lines
    assert [s.n for s in lossy] == list(range(41)) and [s.t_ms for s in lossy] == [100 * k for k in range(41)]
    assert [format_reply(s) for s in lossy] == [format_reply(s) for s in clean]  # same readings
    assert hw.reads == 41 and hw.k == 40  # each sample read once: no double steps
    assert hw.on_calls == clean_hw.on_calls == 20  # and each SET applied once


def test_transact_gives_up_and_passes_refusals_on():
    hw = Hardware()
    bench = BenchProtocol(BenchConfig(), hw)
    codec = ClientCodec()
    with pytest.raises(NoReplyError, match="after 2 resends"):
        transact(lambda data: None, lambda: None, codec, codec.request("READ"), retries=2)
    link = LossyLink(bench, 0, 0.0, 0.0)
    with pytest.raises(ErrorReply, match="RANGE"):
        transact(link.send, link.receive, codec, codec.request("SET", 5.0))


# --- the same transcripts through the C firmware and the Python bench ----------------------------
@pytest.fixture(scope="module")
def c_driver(tmp_path_factory):
    if host_compiler() is None:
        pytest.skip("no host C compiler (gcc or cc) to build firmware/test/test_protocol.c")
    return build_host_driver(tmp_path_factory.mktemp("fw"))


def script(text: str) -> str:
    """Scenario lines: '@...' directives and '!...' raw lines as they are, the rest framed."""
    out = []
    for line in text.strip().splitlines():
        line = line.strip()
        out.append(line if line.startswith("@") else line[1:] if line.startswith("!") else frame(line))
    return "\n".join(out) + "\n"


SCENARIO = """
@hello
ID? 1
!READ 2*00
!READ 2
!READ 2*1G
!read 2
READ  2
READ 007
READ 2 3
SET 3
SET 3 0.5000
FOO 3
!AAAAAAAAAAAAAAAAAAAAAAAAAAAAAAAAAAAAAAAAAAAAAAAAAAAAAAAAAAAAAAAAAAAAAAAAA
!
@clock 5000
RST 4
@advance 100
@temp 21.25
@len 45.321
READ 5
@temp 99.99
READ 5
@advance 100
READ 6
STAT 6
SET 7 0.750
SET 8 1.201
SET 9 -0.100
SET 10 1.2
@advance 1000
@tick
STAT 11
@advance 1000
@tick
!garbage
@advance 1
@tick
SET 12 0.500
SET 13 0
READ 14
RST 15
SET 16 1.000
@temp 120.00
@monitor
@temp 120.01
@monitor
SET 17 0.100
@temp 50.00
@monitor
RST 18
SET 19 1.000
@temp 130.50
READ 20
RST 21
@temp 110.00
READ 22
RST 23
SET 24 0.500
@temp nan
@monitor
SET 25 0.500
@temp 20.00
@len nan
@monitor
SET 26 0.500
!OFF
SET 27 0.500
OFF 28
!OFF 29*00
@ifault 1
@monitor
RST 30
SET 31 0.2
@ifault 0
@len 45.000
@monitor
SET 32 0.2
@advance 4294967295
READ 33
@raw 5354415420333400
@raw 0d0a4f46460d0a
"""


def test_scenario_gives_the_same_bytes_in_c_and_python(c_driver):
    text = script(SCENARIO)
    c_out = run_c_transcript(c_driver, text)
    py_out = run_python_transcript(text)
    assert py_out == c_out
    assert c_out.count("\n") > 70 and "ERR 8 4 RANGE current 1.201 A above I_max 1.200 A" in c_out
    assert "@reset" in c_out


COMMAND_WORDS = ["ID?", "SET", "READ", "STAT", "RST", "OFF", "JUMP", "read"]


def _random_step(rng: random.Random) -> str:
    r = rng.random()
    if r < 0.45:
        cmd = rng.choice(COMMAND_WORDS)
        seq = rng.randrange(6) if rng.random() < 0.7 else rng.randrange(65536)
        if cmd == "SET":
            value = rng.choice(["0", "0.5", "1.200", "1.201", "-0.100", f"{rng.randrange(1300) / 1000:.3f}",
                                "00.1", "1e3", "0.1234"])
            body = f"SET {seq} {value}"
        else:
            body = f"{cmd} {seq}" + (" 1" if rng.random() < 0.05 else "")
        line = frame(body)
        if rng.random() < 0.15:  # garbled on the way: one bit or one byte
            b = bytearray(line.encode())
            i = rng.randrange(len(b))
            b[i] = b[i] ^ (1 << rng.randrange(8)) if rng.random() < 0.5 else rng.randrange(256)
            return "@raw " + bytes(b).hex() + "0a"
        return line
    if r < 0.50:
        return rng.choice(["OFF", "OFF 1", "OFF*00", "", "*00", "garbage", "A" * rng.randrange(60, 70),
                           "READ 1", "ID? 1*10"])
    if r < 0.55:
        return "@raw " + bytes(rng.randrange(256) for _ in range(rng.randrange(1, 12))).hex()
    d = rng.random()
    if d < 0.35:
        return f"@advance {rng.choice([0, 10, 100, 500, 999, 1000, 1001, 1500])}"
    if d < 0.50:
        return rng.choice(["@tick", "@monitor"])
    if d < 0.70:
        return "@temp " + (rng.choice(["nan", "120.00", "120.01"]) if rng.random() < 0.3
                           else f"{rng.randrange(1500, 13000) / 100:.2f}")
    if d < 0.80:
        return "@len " + ("nan" if rng.random() < 0.2 else f"{rng.randrange(30000, 70000) / 1000:.3f}")
    if d < 0.88:
        return f"@ifault {int(rng.random() < 0.3)}"
    if d < 0.94:
        return f"@clock {rng.randrange(2**32)}"
    return "@hello"


@given(st.integers(0, 2**32 - 1))
@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
def test_random_transcripts_give_the_same_bytes_in_c_and_python(c_driver, seed):
    rng = random.Random(seed)
    text = "\n".join(_random_step(rng) for _ in range(rng.randrange(1, 120))) + "\n"
    assert run_python_transcript(text) == run_c_transcript(c_driver, text)


def test_a_long_random_transcript_gives_the_same_bytes(c_driver):
    rng = random.Random(20240611)
    text = "\n".join(_random_step(rng) for _ in range(5000)) + "\n"
    c_out = run_c_transcript(c_driver, text)
    assert run_python_transcript(text) == c_out
    # the run went through every kind of reply and every error code
    for needle in ["\nID ", "\nS ", "\nST ", "OK - OFF", " SET ", " RST*"] + [
            f"ERR - {c} " for c in (1, 2, 8)] + [f" {c} " + n for c, n in
                                                  ((3, "UNKNOWN"), (4, "RANGE"), (5, "SEQ"), (6, "LATCHED"),
                                                   (7, "FAULT"))]:
        assert needle in c_out, needle


# --- the worked example of docs/bench_protocol.md -----------------------------------------------
def doc_session() -> tuple[str, list[str]]:
    """The example session of the protocol page: (the script of its > and @ lines, its < lines)."""
    text = (FIRMWARE.parent / "docs" / "bench_protocol.md").read_text()
    block = text.split("<!-- session:begin -->")[1].split("<!-- session:end -->")[0]
    block = block.split("```text\n")[1].split("```")[0]
    script_lines, expected = [], []
    for line in block.splitlines():
        if line.startswith("> "):
            script_lines.append(line[2:])
        elif line.startswith("< "):
            expected.append(line[2:])
        elif line.startswith("@"):
            script_lines.append(line)
        else:
            assert line.startswith("#") or not line, line
    return "\n".join(script_lines) + "\n", expected


def _replies(transcript: str) -> list[str]:
    return [line for line in transcript.splitlines() if not line.startswith("@")]


def test_the_documented_session_is_what_the_python_bench_answers():
    script_text, expected = doc_session()
    assert len(expected) > 15
    assert _replies(run_python_transcript(script_text)) == expected


def test_the_documented_session_is_what_the_firmware_answers(c_driver):
    script_text, expected = doc_session()
    assert _replies(run_c_transcript(c_driver, script_text)) == expected
