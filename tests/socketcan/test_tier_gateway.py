"""Faults across processes: the emulator on vcan0, ``imu-bench gateway`` between, the DUT shim on
vcan1, the bench listening on the DUT's side (``imu-bench run -i socketcan -c vcan0 --dut-channel
vcan1``), each a process of its own as on a bench; candump on both channels.

One run carries every fault kind, in windows that do not overlap (the tier stays cheap: one run
across processes, after its in-process reference run on this host): the paper's
scenario in fine alignment (FINE from power-on) with a dropout, a stall, a corrupted CRC, ... a
counter freeze long enough to be a fault (the DUT recovers), and a sender restart last. What is
asserted:

- the gateway's fault log (in the run's manifest) is the in-process run's, touch for touch
  (sample k, time, frame ID, action): the gateway counts samples off the frames' SampleCounter;
- candump on vcan1 shows exactly the IMU's frames on vcan0 with the faults applied: the faults of
  bench.faults applied here, independently, to candump's vcan0 log give candump's vcan1 log frame
  for frame, with the same touch records as the gateway's log; and vcan1's IMU frames are the
  in-process run's recorded frames; the DUT's frames pass the other way untouched;
- the DUT's receive checks count what they count in process (CRC, length, counter errors, repeated
  frames, error frames, samples assembled), each kind's share told apart by the fault log;
- for a run that kept up, the DUT's reactions are the in-process run's (samples used and lost,
  plausibility, its FAULT and recovery, its alignment states and the verdict) and each kind's
  reaction of tests/bench/test_faults.py holds across processes.

Pacing: the run goes at ``SPEEDS[0]`` first and its own facts say whether the host kept up (no
kernel drop on either side, every IMU frame on vcan0 through the gateway, transmitter and DUT
lateness within one period: :func:`gateway_kept_up`); if not, once more, unless its own lateness
says the miss was not a transient (:func:`_worth_again`). The wire checks hold at any pace
as long as no frame was lost on the way (:func:`_require_lossless`); the DUT's reactions are
compared only for a run that kept up. Either is skipped with the host's figures otherwise.
"""

from __future__ import annotations

import math
import subprocess
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

import can
import pytest

import dbc
from bench.faults import parse_faults
from bench.run import wiring
from bench.run.gateway_link import to_toml
from bench.scenario import load_scenario
from socketcan_helpers import INS_CYCLE_S, read_json, spawn_receiver

pytestmark = pytest.mark.socketcan

C = dbc.load("classic")
BASE = load_scenario("paper-fig6-8")
CFG = wiring.shim_config(BASE)
FC = CFG.faults
RATE = float(BASE.imu.rate_hz)
DT = 1.0 / RATE
MAX_DELTA = C.spec("IMU_GYRO_X").e2e.max_delta_counter
# a gyro jump no stationary IMU makes: max_rate_rad_s over one period, in counts, times 10 (test_faults)
IMPLAUSIBLE_COUNTS = int(math.ceil(10 * FC.max_rate_rad_s * DT / CFG.gyro_weight_rad))
FREEZE_S, T_FREEZE, T_RESTART = 0.5, 6.5, 9.5
FAULTS = [  # windows 0.3 s apart or more: each reaction is over (E2E window 8 samples) before the next
    {"kind": "drop", "target": "IMU_GYRO_X", "start_s": 0.5, "count": 1},
    # the longest stall tolerated: lost = stall + 1 (the next frame is out of sequence) = max_lost_samples
    {"kind": "stall", "start_s": 1.0, "duration_s": (FC.max_lost_samples - 1) * DT},
    {"kind": "corrupt", "target": "IMU_ACCEL_Y", "start_s": 1.5, "count": 1},
    {"kind": "duplicate", "target": "IMU_GYRO_X", "start_s": 2.0, "count": 1},
    {"kind": "reorder", "target": "IMU_GYRO_X", "start_s": 2.5, "count": 1},
    {"kind": "jump_counter", "target": "IMU_GYRO_X", "start_s": 3.0, "count": 1, "by": MAX_DELTA + 1},
    {"kind": "wrong_dlc", "target": "IMU_GYRO_X", "start_s": 3.5, "count": 1},
    {"kind": "wrong_id", "target": "IMU_GYRO_X", "start_s": 3.8, "count": 1, "as_message": "IMU_GYRO_Y"},
    {"kind": "wrong_data_id", "target": "IMU_GYRO_X", "start_s": 4.1, "count": 1},
    {"kind": "corrupt_valid_crc", "target": "IMU_GYRO_X", "start_s": 4.4, "count": 1, "signal": "GyroCountX",
     "offset": IMPLAUSIBLE_COUNTS},
    # 5 % of a 500 kbit/s bus: ~185 frames/s more on vcan1 (x speed), cheap for a one-CPU guest
    {"kind": "flood", "start_s": 4.7, "duration_s": 0.2, "load": 0.05},
    {"kind": "error_frames", "start_s": 5.0, "duration_s": 0.1},
    # held back within the E2E window: W - min_ok ticks without data leave the stream VALID
    {"kind": "delay", "target": "all", "start_s": 5.3, "duration_s": 0.1, "delay_samples": FC.e2e_window - FC.e2e_min_ok},
    {"kind": "jitter", "target": "imu_sample", "start_s": 5.6, "duration_s": 0.3, "max_s": 2 * DT},
    # persistent: REPEATED frames for 0.5 s are a FaultSampleLoss; the DUT restarts once VALID again
    {"kind": "freeze_counter", "target": "IMU_GYRO_X", "start_s": T_FREEZE, "duration_s": FREEZE_S},
    {"kind": "restart", "start_s": T_RESTART},
]
DURATION_S = 12.0  # room after the restart for the DUT to resynchronise (restart_valid_s = 1 s)
# 1x only: the guest's one CPU runs four processes (emulator, gateway, DUT, the bench) and two
# candumps; 2x was never kept in the runs measured (transmitter p99 30-50 ms late against 5 ms, on a
# quiet host and beside the suite), so trying it first only cost about 50 s of the tier. A second
# 1x run only after a transient miss (_worth_again): beside the suite one run in three was late by
# 40-60 ms for a moment, the next kept up
SPEEDS = (1.0, 1.0)
TRANSIENT_S = 0.5  # a transmitter never more than this behind missed a moment, not a CPU it lacks throughout
ALIGNED, FAULT = 3, 4
# counters of the DUT's receive checks, frame by frame and per sample assembled: the same frames give
# the same counts whenever its ticks run (seen equal even in a run whose host did not keep up)
FRAME_COUNTERS = ("imu_frames", "status_frames", "error_frames", "crc_errors", "length_errors", "counter_errors",
                  "repeated_frames", "e2e_frames_lost", "imu_samples_complete", "imu_samples_incomplete", "status_valid")
# and what also depends on the DUT's time (the previous sample used, the fault policy, restarts), for a run
# that kept up. Left out, with the reason: unknown_ids (the shim process filters unknown IDs in the kernel;
# in process it sees them), samples_held / samples_discarded / resyncs / ins_sent / overload_ticks /
# frames_received (tick timing, publication rate)
SAME_COUNTERS = (*FRAME_COUNTERS, "imu_samples_valid", "imu_samples_lost", "imu_samples_repeated",
                 "imu_samples_out_of_sequence", "implausible", "faults", "restarts")


def _bench(*args: str) -> list[str]:
    return [sys.executable, "-m", "bench.cli.main", *args]


def gateway_kept_up(res: dict | None, speed: float) -> tuple[bool, str]:
    """Whether a run through the gateway kept up at ``speed``, from its own result.json: nothing
    dropped by the kernel on either side, every IMU frame read on vcan0 and received by the gateway
    without a bus error, the transmitter's lateness p99 within one IMU period and the DUT's within
    one INS cycle (the bounds of socketcan_helpers.kept_up), and the verdict's own host check."""
    if res is None:
        return False, "no result.json"
    f, r = res.get("frames") or {}, res.get("run") or {}
    gw = ((r.get("gateway") or {}).get("summary") or {})
    a = gw.get("imu_to_ins") or {}
    bad = []
    if f.get("rx_dropped_frames") != 0:
        bad.append(f"rx_dropped_frames {f.get('rx_dropped_frames')}")
    if r.get("imu_side_frames") != r.get("imu_sent") or a.get("received") != r.get("imu_sent"):
        bad.append(f"imu_sent {r.get('imu_sent')}, read on vcan0 {r.get('imu_side_frames')}, "
                   f"gateway received {a.get('received')}")
    if gw.get("bus_errors") != 0:
        bad.append(f"gateway bus_errors {gw.get('bus_errors')}")
    if (gw.get("kernel_rx_drops") or {}).get("imu_side"):
        bad.append(f"gateway kernel drops {gw['kernel_rx_drops']}")
    period_s = 1.0 / (RATE * speed)
    if r.get("tx_late_p99_s") is None or r["tx_late_p99_s"] > period_s:
        bad.append(f"tx_late_p99_s {r.get('tx_late_p99_s')} > period {period_s:.4f} s")
    if r.get("dut_late_p99_s") is not None and r["dut_late_p99_s"] > INS_CYCLE_S / speed:
        bad.append(f"dut_late_p99_s {r['dut_late_p99_s']:.4f} > INS cycle {INS_CYCLE_S / speed:.4f} s")
    bad += [why for why in res.get("reasons") or [] if why.startswith("host could not keep real time")]
    return (not bad), ("kept up" if not bad else "; ".join(bad))


def _worth_again(res: dict | None, speed: float, next_speed: float) -> bool:
    """Whether a run at ``speed`` that did not keep up is worth one more at ``next_speed``: slower, as
    :func:`_worth_slower` says; at the same speed, only if the miss was a transient (the transmitter
    at most TRANSIENT_S behind at its worst: a shortfall of CPU throughout would have it seconds
    behind by the end, and the same again)."""
    if next_speed < speed:
        return _worth_slower(res, speed, next_speed)
    late = ((res or {}).get("run") or {}).get("tx_late_max_s")
    return late is not None and late <= TRANSIENT_S


def _worth_slower(res: dict | None, speed: float, slower: float) -> bool:
    """Whether a run at ``speed`` that did not keep up could keep up at ``slower``. A transmitter
    that gets a fraction a of the CPU it needs falls behind by (1 - a) of the wall time, so after
    the run's D / speed wall seconds it is late by (1 - a) D / speed; at ``slower`` it needs
    slower / speed of that CPU, which is enough only if a >= slower / speed, i.e. if it ended at
    most (1 - slower / speed) D / speed late. A later one is no use retrying (the tier stays cheap)."""
    if speed <= slower:
        return False
    late = ((res or {}).get("run") or {}).get("tx_late_max_s")
    return late is not None and late <= (1.0 - slower / speed) * DURATION_S / speed


@dataclass
class XRun:
    speed: float
    res: dict
    ref: dict
    manifest: dict
    ref_manifest: dict
    dumps: dict  # "imu" (vcan0), "dut" (vcan1) -> candump log
    ref_log: Path
    run_log: Path  # the bench's recording on the DUT's side (frames.log)
    kept: bool
    why: str
    attempts: list = field(default_factory=list)  # (speed, kept, why, wall_s)
    scenario: object = None

    def line(self) -> str:
        return "; ".join(f"{s:g}x {'kept' if k else 'NOT kept'} ({w}, {t:.1f} s)" for s, k, w, t in self.attempts)


@pytest.fixture(scope="module")
def xrun(socketcan_session, tmp_path_factory) -> XRun:
    root = tmp_path_factory.mktemp("tier-gateway")
    scen = root / "all-kinds.toml"
    scen.write_text(Path(BASE.source).read_text() + to_toml({"faults": FAULTS}))
    scenario = load_scenario(scen)
    common = ["--duration", repr(DURATION_S), "--quiet", "--no-plot"]
    # the in-process reference first, on this host: run beside the guest it took a CPU from the paced
    # processes (the guest stalled 150-300 ms with it, the DUT's ticks late by as much)
    ref = subprocess.run(_bench("run", str(scen), "--out", str(root / "ref"), "--json", str(root / "ref.json"),
                                *common), stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, timeout=600)
    assert ref.returncode in (0, 1, 3), ref.stdout
    imu_ch, dut_ch = socketcan_session.channels[0], socketcan_session.channels[1]
    attempts = []
    for i, speed in enumerate(SPEEDS):
        d = root / f"x{speed:g}-{i}"
        dumps = {}
        handles = []
        for ch in (imu_ch, dut_ch):
            (d / ch).mkdir(parents=True)
            # every data frame and every error frame (error mask all ones)
            handles.append(spawn_receiver(socketcan_session, ["candump", "-l", f"{ch},0:0,#FFFFFFFF"], ch,
                                          cwd=d / ch))
        t0 = time.monotonic()
        try:
            run = socketcan_session.run(
                _bench("run", str(scen), "-i", "socketcan", "-c", imu_ch, "--dut-channel", dut_ch, "--speed",
                       # --realtime: the emulator at SCHED_FIFO in the guest (root there), as an IMU
                       # emulator on a bench would be, so the one CPU goes to the sender first
                       repr(speed), "--realtime", "--out", str(d / "run"), "--json", str(d / "result.json"), *common),
                timeout_s=1.5 * DURATION_S / speed + 240.0)
        finally:
            for h in handles:
                h.interrupt()  # candump closes its log on SIGINT
                h.wait(30)
        wall = time.monotonic() - t0
        assert run.returncode in (0, 1, 3), run.stdout + run.stderr
        res = read_json(d / "result.json")
        kept, why = gateway_kept_up(res, speed)
        attempts.append((speed, kept, why, wall))
        for side, ch in (("imu", imu_ch), ("dut", dut_ch)):
            logs = list((d / ch).glob("candump-*.log"))
            assert len(logs) == 1, logs
            dumps[side] = logs[0]
        if kept or i + 1 == len(SPEEDS) or not _worth_again(res, speed, SPEEDS[i + 1]):
            break
    x = XRun(speed, res, read_json(root / "ref.json"), read_json(d / "run" / "manifest.json"),
             read_json(root / "ref" / "manifest.json"), dumps, root / "ref" / "frames.log", d / "run" / "frames.log",
             kept, why, attempts, scenario)
    print(f"gateway tier: {x.line()}")
    return x


def _require_lossless(xrun) -> None:
    """The wire checks hold at any pace, as long as no frame was lost on the way (a starved reader
    loses frames in the kernel): every frame the emulator sent was received by the gateway, and
    neither of the bench's readers lost one. Otherwise skipped, with the figures."""
    r = xrun.res["run"]
    a = (((r.get("gateway") or {}).get("summary") or {}).get("imu_to_ins") or {})
    if a.get("received") != r.get("imu_sent") or xrun.res["frames"].get("rx_dropped_frames") != 0:
        pytest.skip(f"frames were lost on the way on this host (emulator sent {r.get('imu_sent')}, gateway received "
                    f"{a.get('received')}, kernel drops at the bench {xrun.res['frames'].get('rx_dropped_frames')}): "
                    f"{xrun.line()}")


def _touches(rec: dict) -> list[tuple]:
    return [(t["k"], round(t["t_s"], 6), t["frame_id"], t["message"], t["action"]) for t in rec["touched"]]


def test_the_gateways_fault_log_is_the_in_process_runs(xrun):
    assert xrun.manifest["status"] == "complete" and xrun.res["run"]["layout"] == "gateway"
    assert [r["kind"] for r in xrun.manifest["faults"]] == [f["kind"] for f in FAULTS]
    _require_lossless(xrun)
    recs, ref = xrun.manifest["faults"], xrun.ref_manifest["faults"]
    assert [r["kind"] for r in recs] == [r["kind"] for r in ref]
    for r, q in zip(recs, ref):
        assert r["frames_touched"] == q["frames_touched"] > 0, r["kind"]
        assert _touches(r) == _touches(q), r["kind"]  # the same samples, frames and actions


# ----------------------------------------------------------------------------- the wire: candump on both sides

IMU_IDS = {C.spec(n).frame_id for s in ("imu_sample", "imu_status") for n in C.streams[s]}
INS_IDS = {s.frame_id for s in C.messages if s.stream.startswith("ins_")}


def _frame(m: can.Message) -> tuple:
    if m.is_error_frame:  # an error frame has no sender's ID or data to compare (logs write their own)
        return (True, None, None, b"")
    return (False, m.arbitration_id, bool(m.is_extended_id), bytes(m.data))


STATUS_ID = C.spec("IMU_STATUS").frame_id
KNOWN_IDS = {s.frame_id for s in C.messages}


def _canonical(seq: list[tuple]) -> list[tuple]:
    """The frames a fault adds to a sample (error frames, a flood's unknown IDs) after the sample's
    status frame. In process they follow every frame of the sample; live, the gateway adds them once
    the sample's last imu_sample message has arrived (bench.gateway.live: it cannot wait for a
    status frame that comes only every tenth sample), i.e. just before the status frame. Only the
    order of those two differs, nothing a receiver checks: it is normalised on both sides."""
    out, added = [], []
    for t in seq:
        if t[0] or t[1] not in KNOWN_IDS:
            added.append(t)
            continue
        if t[1] == STATUS_ID:
            out += [t, *added]
        else:
            out += [*added, t]
        added = []
    return out + added


def _log(path: Path) -> list[can.Message]:
    return list(can.LogReader(str(path)))


def _not_ins(frames) -> list[tuple]:
    return [_frame(m) for m in frames if m.is_error_frame or m.arbitration_id not in INS_IDS]


def _reapply(imu_frames: list[can.Message], scenario) -> tuple[list[can.Message], list]:
    """bench.faults applied here to the IMU's frames as candump saw them on vcan0: grouped per
    sample (a frame with a SampleCounter opens its sample; the status frame belongs to the sample
    before it, as the emulator sends it), each group through every fault in order at t = k dt."""
    faults = parse_faults(list(scenario.faults), C, RATE, int(scenario.run.seed))
    for f in faults:
        f.bind_parts(C, C.encoder(), RATE)
    groups: list[tuple[int, list]] = []
    k_prev, wraps = None, 0
    for m in imu_frames:
        spec = C.by_id.get((m.arbitration_id, bool(m.is_extended_id)))
        sc = None
        if spec is not None and any(g.name == dbc.SAMPLE_COUNTER for g in spec.signals):
            sc = dbc.wire.decode_payload(spec, bytes(m.data))[dbc.SAMPLE_COUNTER]
        if sc is not None:
            k = int(sc) + wraps * 65536
            if k_prev is not None and k < k_prev - 32768:  # the 16-bit counter wrapped
                wraps += 1
                k += 65536
            if not groups or groups[-1][0] != k:
                groups.append((k, []))
            k_prev = k
        if not groups:
            groups.append((0, []))
        groups[-1][1].append(m)
    out = []
    for n, (_, frames) in enumerate(groups, start=1):
        k = n  # the IMU's sample index: the n-th sample it sent (SampleCounter restarts with a restart fault)
        for f in faults:
            frames = f.apply(list(frames), k * DT, k)
        out.extend(frames)
    return out, faults


def test_candump_vcan1_is_vcan0_with_the_faults_applied(xrun):
    _require_lossless(xrun)
    side_imu, side_dut = _log(xrun.dumps["imu"]), _log(xrun.dumps["dut"])
    sent = [m for m in side_imu if not m.is_error_frame and m.arbitration_id in IMU_IDS]
    assert len(sent) == xrun.res["run"]["imu_sent"]  # candump saw every frame the emulator sent
    expected, faults = _reapply(sent, xrun.scenario)
    got, want = _canonical(_not_ins(side_dut)), _canonical(_not_ins(expected))
    assert len(got) == len(want), (len(got), len(want))
    first = next((i for i, (a, b) in enumerate(zip(got, want)) if a != b), None)
    assert first is None, f"vcan1 differs from vcan0 + faults at frame {first}: {got[first]} vs {want[first]}"
    # the faults applied here touched what the gateway's log says it touched
    for f, rec in zip(faults, xrun.manifest["faults"]):
        mine = f.record()
        assert mine["frames_touched"] == rec["frames_touched"] and _touches(mine) == _touches(rec), f.KIND


def test_candump_vcan1_is_the_in_process_wire_and_the_dut_frames_pass_untouched(xrun):
    _require_lossless(xrun)
    side_imu, side_dut = _log(xrun.dumps["imu"]), _log(xrun.dumps["dut"])
    # what the DUT got across processes is what it got in process: the same frames, faults applied
    assert _canonical(_not_ins(side_dut)) == _canonical(_not_ins(_log(xrun.ref_log)))
    # the other direction: the DUT's frames on vcan0 are its frames on vcan1, in order, untouched, from
    # the moment the gateway was forwarding (the DUT shim starts first and publishes from then on); the
    # DUT is stopped before the gateway, so its last frame reached vcan0
    ins_dut = [_frame(m) for m in side_dut if not m.is_error_frame and m.arbitration_id in INS_IDS]
    ins_imu = [_frame(m) for m in side_imu if not m.is_error_frame and m.arbitration_id in INS_IDS]
    assert ins_imu and ins_imu == ins_dut[len(ins_dut) - len(ins_imu):]
    gw = xrun.res["run"]["gateway"]["summary"]
    assert gw["ins_to_imu"]["received"] == gw["ins_to_imu"]["sent"] == len(ins_imu)


# ----------------------------------------------------------------------------- the DUT's reactions

def _states(log: Path) -> list[tuple[int, int, dict]]:
    """(SampleCounter, AlignState, signals) of the DUT's INS_STATE records up to the sender's restart
    (after it the IMU's SampleCounter starts again from 1: the records from there on are cut off)."""
    asm = dbc.RecordAssembler(C, ("ins_state",))
    out = []
    for r in asm.feed_all(_log(log)):
        if out and r.sample_counter < out[-1][0]:
            break
        out.append((r.sample_counter, r.signals["AlignState"], r.signals))
    return out


def _require_kept_up(xrun) -> None:
    if not xrun.kept:
        pytest.skip(f"the host did not keep up ({xrun.line()}): the DUT's ticks ran late, and when it faults and "
                    f"restarts depends on them; the wire and frame checks still hold")


def test_the_dut_checks_every_frame_as_in_process(xrun):
    """What the DUT's receive checks count frame by frame (E2E CRC, length, counter, sample assembly)
    depends on the frames alone, not on when its ticks ran: with the same frames (no frame lost on
    the way), the same counts as in process, at any pace. And each kind's share, from the fault log."""
    _require_lossless(xrun)
    c, ref = xrun.res["dut_counters"], xrun.ref["dut_counters"]
    assert {k: c[k] for k in FRAME_COUNTERS} == {k: ref[k] for k in FRAME_COUNTERS}
    touched = {r["kind"]: r["frames_touched"] for r in xrun.manifest["faults"]}
    # bad CRC: the corrupted frame (stale CRC), the frame under another ID, the one with another Data ID
    assert c["crc_errors"] == touched["corrupt"] + touched["wrong_id"] + touched["wrong_data_id"] == 3
    assert c["length_errors"] == touched["wrong_dlc"] == 1
    # REPEATED: the duplicate's copy and every frozen frame
    assert c["repeated_frames"] == touched["duplicate"] + touched["freeze_counter"]
    assert touched["freeze_counter"] == int(round(FREEZE_S * RATE)) - 1  # the first frame of the window sets it
    # every error frame reached the DUT and was counted, never decoded
    assert c["error_frames"] == touched["error_frames"]
    # the flood's frames and the error frames are on the DUT's channel (candump); the shim process filters
    # unknown IDs in the kernel, so they cost it nothing (its counts above are the in-process ones)
    dut_side = _log(xrun.dumps["dut"])
    flood_id = next(r for r in xrun.manifest["faults"] if r["kind"] == "flood")["parameters"]["id"]
    assert sum(1 for m in dut_side if not m.is_error_frame and m.arbitration_id == flood_id) == touched["flood"]
    assert sum(1 for m in dut_side if m.is_error_frame) == touched["error_frames"]


def test_the_dut_reacts_as_in_process(xrun):
    """Samples used or lost, plausibility, the fault policy and the alignment states: the in-process
    run's, for a run that kept up."""
    _require_lossless(xrun)
    _require_kept_up(xrun)
    dut, ref = xrun.res["dut_counters"], xrun.ref["dut_counters"]
    assert {k: dut[k] for k in SAME_COUNTERS} == {k: ref[k] for k in SAME_COUNTERS}
    assert xrun.res["verdict"] == xrun.ref["verdict"], xrun.res["reasons"]
    # the states up to the sender's restart: after it the DUT's records carry SampleCounter from 1 again,
    # which the bench's monitor maps to the nearest index of its own time base (bench.run.monitor.k_of),
    # and what it lists from there depends on when each DUT published (its own clock across processes,
    # every tenth sample used in process); the restart's reactions are counted above (faults, restarts)
    got, want = _before_restart(xrun.res["states"]), _before_restart(xrun.ref["states"])
    assert [s["state"] for s in got] == [s["state"] for s in want], (got, want)
    # ... and when the bus carried each change, from the IMU's first frame: within one INS cycle plus
    # the DUT's lateness (the shim publishes on its own clock across processes, on every tenth sample
    # used in process), plus the time its stream was not VALID beyond the in-process run's: a change
    # gated on the stream being VALID (the restart, restart_valid_s after it is VALID again) comes that
    # much later when samples arrive bunched (a check without a new sample is NONEWDATA in the E2E
    # window), and the DUT counts it: each sample it held for a VALID stream beyond the in-process
    # count is one period (seen beside a loaded suite: 84 held against 46, the restart 0.42 s later).
    # Not the SampleCounter the records carry: a DUT that stopped using samples (the freeze) carries
    # the last one used across processes, the next one used in process
    extra_held = max(0, xrun.res["dut_counters"]["samples_held"] - xrun.ref["dut_counters"]["samples_held"])
    slack_s = INS_CYCLE_S + (xrun.res["run"].get("dut_late_max_s") or 0.0) * xrun.speed + extra_held * DT
    got = [c for c in _bus_changes(xrun.run_log, xrun.speed) if c[2] < T_RESTART]
    want = [c for c in _bus_changes(xrun.ref_log, 1.0) if c[2] < T_RESTART]
    assert [c[:2] for c in got] == [c[:2] for c in want], (got, want)
    for a, b in zip(got, want):
        assert abs(a[2] - b[2]) <= slack_s + 1e-9, (a, b, slack_s)


def _before_restart(states: list[dict]) -> list[dict]:
    """result.json's states up to the sender's restart: in the order the bench saw them, until the
    first whose time goes back (the restarted SampleCounter mapped near the start of the time base)
    or that comes at or after the restart."""
    out = []
    for s in states:
        if s["t_s"] >= T_RESTART or (out and s["t_s"] < out[-1]["t_s"]):
            break
        out.append(s)
    return out


def _bus_changes(log: Path, speed: float) -> list[tuple[int, int, float]]:
    """The DUT's AlignState changes as the bus carried them in a recording: (from, to, t_s), t_s the
    IMU time of the INS_STATE frame that first said it, counted from the IMU's first sample (its
    first frame, IMU_GYRO_X, at one period)."""
    frames = _log(log)
    first = C.spec("IMU_GYRO_X").frame_id
    t0 = next(m.timestamp for m in frames if not m.is_error_frame and m.arbitration_id == first) - DT / speed
    asm = dbc.RecordAssembler(C, ("ins_state",))
    out, prev = [], None
    for m in frames:
        for r in asm.feed_all([m]):
            st = int(r.signals["AlignState"])
            if prev is not None and st != prev:
                out.append((prev, st, (m.timestamp - t0) * speed))
            prev = st
    return out


def test_each_kinds_reaction_across_processes(xrun):
    """The reactions tests/bench/test_faults.py asserts in process that depend on the DUT's time
    (plausibility against the previous sample used, faults, restarts), for a run that kept up."""
    _require_lossless(xrun)
    _require_kept_up(xrun)
    c = xrun.res["dut_counters"]
    touched = {r["kind"]: r["frames_touched"] for r in xrun.manifest["faults"]}
    # plausibility catches the valid-CRC corruption (count 1 <= max_lost_samples: no fault)
    assert c["implausible"] == touched["corrupt_valid_crc"] == 1
    # two faults, two restarts: the frozen counter's FaultSampleLoss, the sender's restart
    assert c["faults"] == 2 and c["restarts"] == 2 and c["resyncs"] >= 1
    states = _states(xrun.dumps["dut"])
    k_freeze, k_restart = int(round(T_FREEZE * RATE)), int(round(T_RESTART * RATE))
    # every fault before the freeze was tolerated: FINE throughout (the paper's case aligns in 300 s)
    assert all(st != FAULT for sc, st, _ in states if sc < k_freeze)
    fault = [(sc, sig) for sc, st, sig in states if st == FAULT and k_freeze <= sc < k_restart]
    assert fault and fault[0][1]["FaultSampleLoss"] == 1
    # not latched: a fresh fine alignment once the stream was VALID for restart_valid_s
    again = [sc for sc, st, _ in states if st == 2 and fault[0][0] < sc < k_restart]
    assert again and (again[0] - fault[0][0]) * DT >= FC.restart_valid_s - INS_CYCLE_S


STRAY = ("import os, sys\n"
         "mark = sys.argv[1].encode()\n"
         "for p in os.listdir('/proc'):\n"
         "    if p.isdigit() and int(p) != os.getpid():\n"
         "        try: a = open(f'/proc/{p}/cmdline', 'rb').read()\n"
         "        except OSError: continue\n"
         "        if mark in a and b'STRAY' not in a: print(p, a.replace(b'\\0', b' ')[:120])\n")


def test_sigint_stops_every_child_and_the_run_is_interrupted_complete(socketcan_session, tmp_path):
    """Ctrl-C during a run through the gateway: the bench stops the emulator, the DUT and the gateway
    (none is left running), and every artifact is complete: result.json and the manifest say
    "interrupted", the gateway's record is complete, the logs hold what was recorded."""
    imu_ch, dut_ch = socketcan_session.channels[0], socketcan_session.channels[1]
    out = tmp_path / "run"
    scen = tmp_path / "faulty.toml"
    scen.write_text(Path(BASE.source).read_text() + to_toml({"faults": FAULTS[:3]}))
    h = socketcan_session.spawn(_bench("run", str(scen), "-i", "socketcan", "-c", imu_ch, "--dut-channel", dut_ch,
                                       "--speed", "1.0", "--duration", "60", "--out", str(out), "--json",
                                       str(tmp_path / "result.json"), "--quiet", "--no-plot"))
    log = out / "frames.log"
    deadline = time.monotonic() + 240
    while not (log.exists() and log.read_bytes().count(b"\n") >= 200):  # frames through the gateway, recorded
        assert h.poll() is None, h.stderr
        assert time.monotonic() < deadline, "the run did not record 200 frames in 240 s"
        time.sleep(0.1)
    h.interrupt()
    assert h.wait(120) == 130, h.stderr
    assert h.stderr.strip().count("\n") == 0 and "Traceback" not in h.stderr, h.stderr
    stray = socketcan_session.run([sys.executable, "-c", STRAY, str(out)], timeout_s=60)
    assert stray.returncode == 0 and stray.stdout.strip() == "", f"children left running: {stray.stdout}"
    res, manifest = read_json(out / "result.json"), read_json(out / "manifest.json")  # (--json: completed runs only)
    assert res["verdict"] == "interrupted" and manifest["status"] == "interrupted"
    assert manifest["frames_recorded"] == sum(1 for _ in can.LogReader(str(log))) >= 200
    gw = read_json(out / "gateway" / "manifest.json")
    assert gw["status"] == "interrupted" and gw["frames_logged"]["to.log"] > 0  # the gateway's record is complete
    assert [r["kind"] for r in manifest["faults"]] == [f["kind"] for f in FAULTS[:3]]
    assert (out / "frames-imu-side.log").stat().st_size > 0
