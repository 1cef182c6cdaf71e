"""The generated checks (``Checker.check``, ``Checker.check_raw``) against the step-by-step
``Checker.check_reference``, frame for frame, on streams with every kind of damage.

Three checkers see the same frames; each keeps its own counter state, so equal results on every
frame also mean equal state. The streams come from the contract's own encoder, damaged by
tests/dbc/frame_mutations.py (seeded).
"""

import random

import pytest

import dbc
from bench.perf.rows import imu_signals
from tests.dbc.frame_mutations import mutate

N_SAMPLES = 3000  # about 900 damaged samples per layout: every damage kind a few dozen times


def _stream(layout: str, seed: int):
    c = dbc.load(layout)
    enc = c.encoder()
    rng = random.Random(seed)
    for k in range(N_SAMPLES):
        fs = enc.encode_stream("imu_sample", imu_signals(k), timestamp=k * 0.01)
        if k % 10 == 0:
            fs += enc.encode_stream("imu_status", {"TimeTag": k * 10, "GyroTemp": 40.0, "AccelTemp": 20.0 + k * 1e-3,
                                                   "WarmingUp": 1, "GyroBitFail": 0, "AccelBitFail": 0,
                                                   "DitherRaw": 0}, timestamp=k * 0.01)
        yield from mutate(fs, rng, c)


def _key(r):
    return (r.status, r.spec.name if r.spec is not None else None, r.signals, r.counter, r.lost)


@pytest.mark.parametrize("layout", dbc.LAYOUTS)
def test_generated_checks_agree_with_the_reference_on_damaged_streams(layout):
    c = dbc.load(layout)
    ref, fast, raw = c.checker(), c.checker(), c.checker()
    seen = set()
    for f in _stream(layout, seed=19):
        want = _key(ref.check_reference(f))
        assert _key(fast.check(f)) == want, f
        st, comp, payload, counter, lost = raw.check_raw(f)
        signals = comp.decode(payload) if payload is not None else None
        assert (st, comp.name if comp is not None else None, signals, counter, lost) == want, f
        seen.add(want[0])
    # the damage reached every status a frame can have here (else the comparison proved less)
    assert seen == set(dbc.Status), set(dbc.Status) - seen


@pytest.mark.parametrize("layout", dbc.LAYOUTS)
def test_generated_crc_and_extractor_agree_with_the_reference_loops(layout):
    from dbc.compiled import decode_signals

    c = dbc.load(layout)
    chk = c.checker()
    rng = random.Random(5)
    for spec in c.messages:
        comp = chk.compiled(spec.name)
        names = comp.payload
        extract = chk.extractor(spec.name, names)
        for _ in range(300):
            data = bytes(rng.randrange(256) for _ in range(spec.length))
            assert comp.crc(data) == comp.crc_reference(data)
            raw = int.from_bytes(data, "little")
            ref = decode_signals(comp, raw)
            assert comp.decode(raw) == ref
            assert extract(raw) == tuple(ref[n] for n in names)
