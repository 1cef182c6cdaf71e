"""`imu-bench perf --quick` runs and prints every row (no timing is asserted anywhere here), and
the fast paths written for performance give exactly what their references give:

- the codec's generated encoders, decoders and unrolled CRCs against the reference loop, the
  bit-by-bit CRC definitions and cantools;
- the recorder's candump writer against python-can's ``CanutilsLogWriter``, byte for byte;
- the timeline's column store against the rows put in.
"""

import functools
import io
import json
import math
import subprocess
import sys
from pathlib import Path

import can
import pytest
from hypothesis import given, settings, strategies as st

import dbc
from bench.perf import rows as perf
from bench.run.recorder import CandumpWriter
from bench.report.artifacts import Timeline
from bench.run.monitor import TimelineRow
from tests.crc_reference import crc8_bitwise, crc16_bitwise

BIN = Path(sys.executable).parent
IMU_BENCH = str(BIN / "imu-bench")
CASE_PREFIXES = ("1 end to end", "2 codec", "3 DUT shim", "4 pacing", "5 memory", "6 SocketCAN", "7 DUT modes")


# ------------------------------------------------------------------------------- the command
def _perf_quick(out: Path, only: str) -> subprocess.CompletedProcess:
    return subprocess.run([IMU_BENCH, "perf", "--quick", "--only", only, "--json", str(out / "perf.json"),
                           "--markdown", str(out / "perf.md")], capture_output=True, text=True, timeout=600)


# case 6 needs the SocketCAN tier; the others run beside it on the other worker (the modes case
# has its own test below)
OFF_BUS_CASES = "end_to_end,codec,shim,pacing,memory,emulator,campaign"


@pytest.fixture(scope="module")
def quick_off_bus(tmp_path_factory):
    out = tmp_path_factory.mktemp("perf")
    return out, _perf_quick(out, OFF_BUS_CASES)


@pytest.fixture(scope="module")
def quick_socketcan(tmp_path_factory, socketcan_session):
    # the tier's provider comes first, so on a fresh machine its tools are installed
    # (IMU_BENCH_INSTALL=1, as make test asks) before perf looks for them
    out = tmp_path_factory.mktemp("perf-socketcan")
    return out, _perf_quick(out, "socketcan")


def _check_quick_rows(out: Path, p: subprocess.CompletedProcess, prefixes: tuple[str, ...]) -> None:
    assert p.returncode == 0, p.stdout + p.stderr
    doc = json.loads((out / "perf.json").read_text())
    rows = doc["rows"]
    assert doc["quick"] is True and doc["complete"] is True and doc["machine"]["cores"] >= 1
    assert all(set(r) == set(perf.ROW_KEYS) for r in rows)
    assert not [r for r in rows if r["name"] == "failed"], [r["note"] for r in rows if r["name"] == "failed"]
    for prefix in prefixes:  # every case of issue 9 asked for has at least one row
        assert any(r["case"] == prefix for r in rows), prefix
    table = p.stdout
    md = (out / "perf.md").read_text()
    for r in rows:
        assert r["name"] in table and r["name"] in md, r["name"]
        if r["value"] is None:  # only a case that could not measure here, and it says why
            assert r["note"], r
        else:
            assert math.isfinite(r["value"]), r
        if r["baseline_value"] is not None and r["value"] is not None and r["baseline_value"] != 0:
            assert r["ratio"] == pytest.approx(r["value"] / r["baseline_value"])  # the stated definition
        assert r["better"] in (perf.HIGHER, perf.LOWER, perf.CLOSER)
        assert r["met"] is None  # quick mode judges no target: its runs are too short to mean anything
    assert "ratio = value / baseline value" in table


@pytest.mark.slow
def test_quick_runs_and_prints_every_row_off_the_bus(quick_off_bus):
    _check_quick_rows(*quick_off_bus, tuple(c for c in CASE_PREFIXES if c not in ("6 SocketCAN", "7 DUT modes")))


@pytest.mark.socketcan
def test_quick_socketcan_case_runs_and_prints_its_rows(quick_socketcan):
    _check_quick_rows(*quick_socketcan, ("6 SocketCAN",))


def test_modes_case_runs_quick_with_each_mode_against_fixed_gain_and_the_tick_budget(tmp_path):
    # issue 16: the DUT's cost per sample in each alignment mode at 400 Hz, the Kalman update sample
    # against the tick budget; the rows' form only (no timing is asserted)
    from dut_shim.config import ALIGNMENT_MODES

    p = subprocess.run([IMU_BENCH, "perf", "--quick", "--only", "modes", "--json", str(tmp_path / "perf.json")],
                       capture_output=True, text=True, timeout=120)
    assert p.returncode == 0, p.stdout + p.stderr
    rows = json.loads((tmp_path / "perf.json").read_text())["rows"]
    assert rows and all(r["case"] == "7 DUT modes" and set(r) == set(perf.ROW_KEYS) for r in rows), rows
    by_name = {r["name"]: r for r in rows}
    for mode in ALIGNMENT_MODES:
        for stat, base in (("mean", "fixed-gain mode's mean, same run"), ("p99", "fixed-gain mode's p99, same run")):
            r = by_name[f"{mode}: {stat} cost per sample, 400 Hz"]
            assert r["unit"] == "us" and r["better"] == perf.LOWER and r["baseline"] == base, r
            assert 0 < r["value"] < math.inf and r["baseline_value"] > 0, r
            assert r["ratio"] == pytest.approx(r["value"] / r["baseline_value"]), r
            assert r["baseline_value"] == by_name[f"fixed-gain: {stat} cost per sample, 400 Hz"]["value"], r
            assert r["name"] in p.stdout
    assert by_name["fixed-gain: mean cost per sample, 400 Hz"]["ratio"] == pytest.approx(1.0)
    budget = by_name["kalman: update sample (every 0.1 s), p99"]
    assert budget["baseline_value"] == pytest.approx(2500.0) and budget["target"] == "<= 2500 us", budget
    assert budget["ratio"] == pytest.approx(budget["value"] / 2500.0) and budget["met"] is None, budget  # quick
    upd = by_name["kalman: update sample (every 0.1 s), mean"]
    assert upd["value"] > 0 and upd["baseline_value"] > 0 and "update samples" in upd["note"], upd


def test_bad_case_is_one_line_exit_2():
    p = subprocess.run([IMU_BENCH, "perf", "--quick", "--only", "codec,warp"], capture_output=True, text=True,
                       timeout=60)
    assert p.returncode == 2
    assert p.stderr.strip().count("\n") == 0 and "'warp'" in p.stderr and "Traceback" not in p.stderr


# ------------------------------------------------------------------------------- codec fast paths
_crc8_bitwise, _crc16_bitwise = crc8_bitwise, crc16_bitwise


def _crc_by_definition(spec: dbc.MessageSpec, data: bytes) -> int:
    e = spec.e2e
    n = e.profile.crc_bits // 8
    body = bytes(data[:e.crc_byte]) + bytes(data[e.crc_byte + n:])
    did = bytes((e.data_id & 0xFF, e.data_id >> 8))
    return _crc8_bitwise(did + body) if e.profile.name == "P11" else _crc16_bitwise(body + did)


ALL_SPECS = [(layout, m) for layout in dbc.LAYOUTS for m in dbc.load(layout).messages]


@functools.cache
def _codec(layout: str) -> tuple:
    """One encoder and one checker per layout, built once (each generates its code: about 4 and 8 ms,
    most of a property example's cost when built per example). The tests pass the counter to the
    encoder and ``reset()`` the checker before each check, so each example sees them as new."""
    c = dbc.load(layout)
    return c.encoder(), c.checker()


def _raw_values(draw, spec):
    """Raw integers for every payload signal, anywhere in the signal's DBC range."""
    out = {}
    for s in spec.signals:
        if s.name in spec.payload_signals:
            lo = -(1 << (s.length - 1)) if s.signed else 0
            hi = (1 << (s.length - 1)) - 1 if s.signed else (1 << s.length) - 1
            if s.minimum is not None:
                lo = max(lo, math.ceil((s.minimum - s.offset) / s.scale - 1e-9))
            if s.maximum is not None:
                hi = min(hi, math.floor((s.maximum - s.offset) / s.scale + 1e-9))
            out[s] = draw(st.integers(lo, hi))
    return out


@settings(max_examples=300, deadline=None)
@given(data=st.data(), which=st.integers(0, len(ALL_SPECS) - 1), counter=st.integers(0, 255))
def test_generated_encoder_and_crc_give_the_reference_bytes(data, which, counter):
    layout, spec = ALL_SPECS[which]
    c = dbc.load(layout)
    raw = _raw_values(data.draw, spec)
    values = {s.name: (r if s.is_integer else r * s.scale + s.offset) for s, r in raw.items()}
    counter %= spec.e2e.profile.counter_modulus
    encoder, checker = _codec(layout)
    f = encoder.encode(spec.name, values, counter=counter)
    got = bytes(f.data)
    # the reference: cantools packs the same raw values, with the counter and the CRC by definition
    cm = c.db.get_message_by_name(spec.name)
    ref_sig = {s.name: r for s, r in raw.items()}
    ref_sig[spec.e2e.counter_signal] = counter
    ref_sig[spec.e2e.crc_signal] = 0
    body = cm.encode(ref_sig, scaling=False, strict=True, padding=False)
    crc = _crc_by_definition(spec, body)
    ref_sig[spec.e2e.crc_signal] = crc
    assert got == cm.encode(ref_sig, scaling=False, strict=True, padding=False)
    # and back: the generated decoder gives the reference decode (same values, same types)
    checker.reset()  # a receiver that has seen nothing yet
    r = checker.check(f)
    assert r.status == dbc.Status.INITIAL and r.counter == counter
    from dbc.codec import decode_signals
    comp = checker._std.get(spec.frame_id) or checker._ext[spec.frame_id]
    ref = decode_signals(comp, int.from_bytes(got, "little"))
    assert r.signals == ref and [type(v) for v in r.signals.values()] == [type(v) for v in ref.values()]


@settings(max_examples=300, deadline=None)
@given(which=st.integers(0, len(ALL_SPECS) - 1), payload=st.binary(min_size=64, max_size=64))
def test_checker_crc_verdict_is_the_definition_on_any_payload(which, payload):
    layout, spec = ALL_SPECS[which]
    data = payload[:spec.length]
    e = spec.e2e
    n = e.profile.crc_bits // 8
    carried = int.from_bytes(data[e.crc_byte:e.crc_byte + n], "little")
    frame = can.Message(arbitration_id=spec.frame_id, is_extended_id=spec.is_extended_id, data=data,
                        is_fd=spec.is_fd)
    checker = _codec(layout)[1]
    checker.reset()  # a receiver that has seen nothing yet
    r = checker.check(frame)
    good = carried == _crc_by_definition(spec, data)
    assert (r.status != dbc.Status.BAD_CRC) == good
    assert (r.signals is not None) == good


BAD_VALUES = [2**32, -1, 1.5, math.nan, math.inf, -math.inf, "7", None, 1e300]


@pytest.mark.parametrize("layout, spec", ALL_SPECS, ids=[f"{lay}-{m.name}" for lay, m in ALL_SPECS])
def test_encoder_errors_are_the_reference_errors(layout, spec):
    """Whatever the generated encoder refuses goes to the reference loop, which raises (or not)
    exactly as before: compare with the reference loop called directly."""
    c = dbc.load(layout)
    comp = c.encoder()._compiled[spec.name]
    base = {n: 0 for n in spec.payload_signals}
    for s in spec.signals:
        if s.name in base and s.minimum is not None and s.minimum > 0:
            base[s.name] = s.minimum
    for name in spec.payload_signals:
        for bad in BAD_VALUES:
            sig = {**base, name: bad}
            try:
                expect = ("ok", comp.encode_reference(sig))
            except Exception as err:  # noqa: BLE001 - the reference's behaviour, whatever it is
                expect = (type(err), str(err))
            try:
                got = ("ok", int.from_bytes(c.encoder().encode_bytes(spec.name, sig), "little")
                       & ~((comp.counter_mask << comp.counter_shift) | (comp.crc_mask << comp.crc_shift)))
            except Exception as err:  # noqa: BLE001
                got = (type(err), str(err))
            assert got == expect, (name, bad)
        missing = {k: v for k, v in base.items() if k != name}
        with pytest.raises(dbc.EncodeError, match=f"{name}: missing"):
            c.encoder().encode_bytes(spec.name, missing)


# ------------------------------------------------------------------------------- recorder fast path
_frames = st.builds(
    lambda ts, ident, ext, kind, chan, data, fd, rx, brs, esi: can.Message(
        timestamp=ts, arbitration_id=ident if ext else ident & 0x7FF, is_extended_id=ext,
        is_remote_frame=kind == "remote", is_error_frame=kind == "error", channel=chan,
        data=data if fd else data[:8], is_fd=fd, is_rx=rx, bitrate_switch=brs, error_state_indicator=esi),
    st.one_of(st.floats(0, 2e9, allow_nan=False), st.sampled_from([0.0, 1.5, 1e-7])),
    st.integers(0, 2**29 - 1), st.booleans(), st.sampled_from(["data"] * 8 + ["remote", "error"]),
    st.sampled_from([None, 0, 1, "2", "vcan0", "virtual-ch", "can1", "bench 7"]),
    st.binary(max_size=64), st.booleans(), st.booleans(), st.booleans(), st.booleans())


@settings(max_examples=200, deadline=None)
@given(frames=st.lists(_frames, min_size=1, max_size=40))
def test_candump_writer_writes_what_python_can_writes(frames):
    ours, theirs = io.StringIO(), io.StringIO()
    w_ours, w_theirs = CandumpWriter(ours), can.CanutilsLogWriter(theirs)
    for f in frames:
        w_ours.on_message_received(f)
        w_theirs.on_message_received(f)
    assert ours.getvalue() == theirs.getvalue()


@settings(max_examples=200, deadline=None)
@given(frames=st.lists(_frames, min_size=1, max_size=40), split=st.integers(0, 40), share=st.booleans())
def test_candump_writer_in_blocks_writes_what_python_can_writes(frames, split, share):
    # write_frames (the in-memory run's recorder, a step's frames at once, a sample's timestamp
    # formatted once) against python-can's writer; ``share``: consecutive frames share timestamps
    if share:
        for a, b in zip(frames, frames[1:]):
            if b.timestamp != a.timestamp and hash(b.timestamp) % 2:
                b.timestamp = a.timestamp
    ours, theirs = io.StringIO(), io.StringIO()
    w_ours, w_theirs = CandumpWriter(ours), can.CanutilsLogWriter(theirs)
    w_ours.write_frames(frames[:split])
    w_ours.write_frames(frames[split:])
    for f in frames:
        w_theirs.on_message_received(f)
    assert ours.getvalue() == theirs.getvalue()


def test_candump_writer_log_rereads_with_python_can(tmp_path):
    enc = dbc.load("fd").encoder()
    sent = [enc.encode("IMU_SAMPLE", perf.imu_signals(k), timestamp=k * 0.0025, channel="vcan0") for k in range(50)]
    path = tmp_path / "x.log"
    w = CandumpWriter(path)
    for f in sent:
        w.on_message_received(f)
    w.stop()
    back = list(can.LogReader(str(path)))
    assert [(b.arbitration_id, bytes(b.data), b.is_fd, b.bitrate_switch) for b in back] == \
        [(f.arbitration_id, bytes(f.data), f.is_fd, f.bitrate_switch) for f in sent]
    # timestamps are written with 6 decimals (%f): equal to the microsecond
    assert all(abs(b.timestamp - f.timestamp) <= 0.5e-6 for b, f in zip(back, sent))


# ------------------------------------------------------------------------------- timeline columns
def test_timeline_columns_hold_the_rows():
    tl = Timeline()
    rows = [TimelineRow(k=k, t_s=k / 100, state=("fine", "aligned")[k % 2], heading_averaged=bool(k % 3),
                        roll_rad=1e-5 * k, pitch_rad=-2e-6 * k, heading_rad=6.28 - 1e-4 * k,
                        heading_inst_rad=1e-3 * k, truth_roll_rad=1e-6, truth_pitch_rad=0.0, truth_heading_rad=0.5,
                        w_E_c=math.nan if k == 3 else 1e-7 * k, w_N_c=5e-5)
            for k in range(1, 40)]
    for r in rows:
        tl.add(r)
    cols = tl.columns()
    assert len(tl) == len(rows)
    assert list(cols["state"]) == [r.state for r in rows]
    for name, attr in (("t_s", "t_s"), ("k", "k"), ("roll_err_rad", "roll_err_rad"),
                       ("heading_err_rad", "heading_err_rad"), ("heading_inst_err_rad", "heading_inst_err_rad"),
                       ("ctrl_rate_e_radps", "w_E_c"), ("heading_averaged", "heading_averaged")):
        want = [float(getattr(r, attr)) for r in rows]
        got = cols[name].tolist()
        assert all((math.isnan(a) and math.isnan(b)) or a == b for a, b in zip(got, want)), name
    assert Timeline().columns()["t_s"].shape == (0,)


def test_frame_payload_copies_are_independent_and_pickle_plainly():
    """The encoder's payloads deep-copy fast (python-can's virtual bus copies every frame per
    receiver); a copy must still be a new buffer with the same bytes, and a pickle must not need
    this package to load."""
    import copy
    import pickle

    f = dbc.load("classic").encoder().encode("IMU_GYRO_X", {"SampleCounter": 1, "GyroCountX": 2})
    g = copy.deepcopy(f)
    assert isinstance(f.data, bytearray) and g.data == f.data and g.data is not f.data
    g.data[3] ^= 0xFF
    assert g.data != f.data  # independent
    p = pickle.loads(pickle.dumps(f.data))
    assert type(p) is bytearray and p == f.data
    assert b"dbc.codec" not in pickle.dumps(f.data)


# ------------------------------------------------------------------------------- truth writer fast path
def test_truth_writer_writes_what_csv_writer_writes(tmp_path):
    # the rows as one %-format per row against csv.writer of the f-strings it replaced
    import csv
    from types import SimpleNamespace

    import numpy as np

    from bench.run.recorder import TruthWriter

    rng = np.random.default_rng(5)
    n = 500
    x = rng.normal(0.0, 10.0, size=(5, n)) * 10.0 ** rng.integers(-15, 8, size=(5, n))
    x[:, :6] = np.array([0.0, -0.0, np.nan, np.inf, -np.inf, 1e300])[None, :]
    chunk = SimpleNamespace(k=np.arange(1, n + 1, dtype=np.int64), t_s=np.arange(1, n + 1) / 400.0,
                            truth_roll_rad=x[0], truth_pitch_rad=x[1], truth_heading_rad=x[2],
                            gyro_temp_degC=x[3], accel_temp_degC=x[4], warming_up=rng.random(n) < 0.5)
    for every in (1, 7):
        w = TruthWriter(tmp_path / f"t{every}.csv", every=every)
        w.write_chunk(chunk)
        w.close()
        ref = io.StringIO(newline="")
        cw = csv.writer(ref)
        cw.writerow(TruthWriter.COLUMNS)
        sl = slice(None, None, every)
        cw.writerows((int(k), f"{t:.6f}", f"{r:.12g}", f"{p:.12g}", f"{h:.12g}", f"{g:.4f}", f"{a:.4f}", int(wu))
                     for k, t, r, p, h, g, a, wu in zip(chunk.k[sl], chunk.t_s[sl], x[0][sl], x[1][sl], x[2][sl],
                                                        x[3][sl], x[4][sl], chunk.warming_up[sl]))
        assert (tmp_path / f"t{every}.csv").read_bytes() == ref.getvalue().encode()
