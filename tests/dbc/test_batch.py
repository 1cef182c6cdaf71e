"""dbc.batch: rows encoded at once are the per-frame encoder's bytes, and the row checker is the checker.

Random signals over each signal's whole raw range, its extremes (the DBC minimum and maximum,
the raw range's ends) and values just outside it, both layouts, every message of the IMU
streams; then the counter plan against faults that reset or advance the encoder mid-batch.
"""

from __future__ import annotations

import numpy as np
import pytest

import dbc
from dbc.batch import BatchEncoder, check_rows, field_values

STREAMS = ("imu_sample", "imu_status")


def _signals(contract, stream):
    return {s.name: s for spec in contract.stream_messages(stream) for s in spec.signals
            if s.name in spec.payload_signals}


def _column(sig, n, rng):
    """Random values over the signal's encodable range with its extremes mixed in."""
    lo_raw = -(1 << (sig.length - 1)) if sig.signed else 0
    hi_raw = (1 << (sig.length - 1)) - 1 if sig.signed else (1 << sig.length) - 1
    lo = lo_raw * sig.scale + sig.offset
    hi = hi_raw * sig.scale + sig.offset
    if sig.minimum is not None:
        lo = max(lo, sig.minimum)
    if sig.maximum is not None:
        hi = min(hi, sig.maximum)
    if sig.is_integer:
        v = rng.integers(int(np.ceil(lo)), int(np.floor(hi)) + 1, size=n, dtype=np.int64)
        v[:4] = [int(np.ceil(lo)), int(np.floor(hi)), int(np.ceil(lo)), 0 if lo <= 0 <= hi else int(np.ceil(lo))]
        return v
    v = rng.uniform(lo, hi, size=n)
    # the extremes, and values exactly half a raw step off (round half to even decides)
    v[:4] = [lo, hi, sig.offset + 0.5 * sig.scale, sig.offset + 2.5 * sig.scale]
    return np.clip(v, lo, hi)


@pytest.mark.parametrize("layout", dbc.LAYOUTS)
@pytest.mark.parametrize("stream", STREAMS)
def test_rows_are_the_per_frame_bytes(layout, stream):
    c = dbc.load(layout)
    rng = np.random.default_rng(19)
    n = 3000
    cols = {name: _column(sig, n, rng) for name, sig in _signals(c, stream).items()}
    ref = c.encoder()
    batch = BatchEncoder(c)
    for _ in range(7):  # counters not at zero: the batch starts from the encoder's own
        ref.encode_stream(stream, {k: v[0].item() for k, v in cols.items()})
        batch.encode_stream(stream, {k: v[0].item() for k, v in cols.items()})
    rows = batch.encode_rows(stream, cols, n)
    assert rows.n_ok == n
    for i in range(n):
        want = ref.encode_stream(stream, {k: v[i].item() for k, v in cols.items()})
        got = [bytes(m.payload[i]) for m in rows.messages]
        assert got == [bytes(f.data) for f in want], (layout, stream, i)


@pytest.mark.parametrize("layout", dbc.LAYOUTS)
def test_a_value_the_encoder_refuses_ends_the_batch_there(layout):
    c = dbc.load(layout)
    sigs = _signals(c, "imu_sample")
    n = 50
    rng = np.random.default_rng(3)
    cols = {name: _column(sig, n, rng) for name, sig in sigs.items()}
    name, sig = next((k, s) for k, s in sigs.items() if s.is_integer)
    cols[name] = cols[name].astype(np.float64)
    cols[name][17] = cols[name][17] + 0.5  # not an integer: the per-frame encoder refuses it
    assert BatchEncoder(c).encode_rows("imu_sample", cols, n).n_ok == 17
    cols[name][17] = float((1 << sig.length) + 5)  # out of range
    assert BatchEncoder(c).encode_rows("imu_sample", cols, n).n_ok == 17
    del cols[name]  # missing: nothing can be vouched for
    assert BatchEncoder(c).encode_rows("imu_sample", cols, n).n_ok == 0


def test_the_counter_plan_settles_where_the_caller_is():
    c = dbc.load("classic")
    enc = BatchEncoder(c)
    names = c.streams["imu_sample"]
    n = 40
    enc.plan({name: range(n + 1) for name in names})
    enc.position = 13
    assert enc.planned
    assert enc.peek_counter(names[0]) == 13 % 15 and not enc.planned  # settled at 13 rows, the plan ends
    enc.plan({name: range(n + 1) for name in names})
    enc.position = 5
    sig = {s: 0 for s in c.spec(names[0]).payload_signals}
    enc.encode(names[0], sig, counter=3, advance=False)  # a forced counter, not advanced: no settling
    assert enc.planned
    enc.reset()
    assert not enc.planned and enc.peek_counter(names[0]) == 0


@pytest.mark.parametrize("layout", dbc.LAYOUTS)
def test_row_check_is_the_checker(layout):
    c = dbc.load(layout)
    rng = np.random.default_rng(7)
    spec = c.stream_messages("imu_sample")[0]
    enc = c.encoder()
    sig = {s: 0 for s in spec.payload_signals}
    frames = []
    counters = [0, 1, 2, 2, 3, 7, 8, 1, 2, 3, 3, 4] + list(range(5, 15)) * 2
    mod = spec.e2e.profile.counter_modulus
    for cnt in counters:
        sig = {s: int(rng.integers(0, 1000)) for s in spec.payload_signals}
        frames.append(bytearray(enc.encode_bytes(spec.name, sig, counter=cnt % mod, advance=False)))
    for j in (4, 9, 20):  # bad CRCs
        frames[j][0] ^= 0x10
    if mod < 256:  # a counter out of range (P11: 15) with a good CRC
        sig = {s: 1 for s in spec.payload_signals}
        raw = bytearray(enc.encode_bytes(spec.name, sig, counter=0, advance=False))
        frames.append(raw)
    chk = c.checker()
    import can

    want = [chk.check(can.Message(arbitration_id=spec.frame_id, is_extended_id=spec.is_extended_id, data=f,
                                  is_fd=spec.is_fd, check=False)) for f in frames]
    d = np.frombuffer(b"".join(frames), dtype=np.uint8).reshape(len(frames), spec.length)
    for split in (0, 5, len(frames)):  # in two blocks, the state carried
        a = check_rows(spec, d[:split], None)
        b = check_rows(spec, d[split:], a.last)
        crc_ok = np.concatenate([a.crc_ok, b.crc_ok])
        assert crc_ok.tolist() == [w.status is not dbc.Status.BAD_CRC for w in want]
        assert a.bad_crc + b.bad_crc == sum(w.status is dbc.Status.BAD_CRC for w in want)
        errs = sum(w.status in (dbc.Status.REPEATED, dbc.Status.WRONG_SEQUENCE) for w in want)
        assert a.counter_errors + b.counter_errors == errs
        assert a.lost + b.lost == sum(w.lost for w in want if w.status is not dbc.Status.OK)
        sc = np.concatenate([field_values(spec, d[:split], "SampleCounter"), field_values(spec, d[split:], "SampleCounter")])
        assert [int(x) for x, w in zip(sc, want) if w.signals is not None] == [
            w.signals["SampleCounter"] for w in want if w.signals is not None]
