"""Cases 1-3 of ``imu-bench perf``: how fast frames go, in one process.

1. end to end: the paper's scenario (300 s) at 100 and 400 Hz, both layouts, recording on;
   real-time factor of the runner's loop against the raw baseline: *the run's own frames*, read
   back from its recording, encoded with cantools (``Message.encode``) and passed through
   python-can's virtual bus (``send`` + ``recv``), nothing else;
2. the codec: frames/s of encode-with-E2E and of decode-and-check against plain cantools
   ``Message.encode`` and ``Message.decode`` of the same messages;
3. the DUT shim: microseconds per IMU sample against the codec's check of the same frames
   (``dut_shim.benchmark``);

(the emulator's own benchmark is :mod:`bench.perf.emulator`).
"""

from __future__ import annotations

import tempfile
import time
from pathlib import Path

import can

import dbc
from bench.perf.rows import LOWER, best_wall_s, imu_signals, row, virtual_channel

E2E_TARGET_RTF = 100.0
E2E_TARGET_RATIO = 0.5


def raw_baseline_wall_s(contract: dbc.Contract, log_path: Path, batch: int = 4096) -> tuple[float, int]:
    """Wall time of the raw baseline for the frames of a recording: cantools encode + virtual bus.

    The log is read back in batches (constant memory); each batch is decoded by cantools into
    signal dicts *outside* the timing, then timed: ``Message.encode`` of the dict,
    ``can.Message``, ``send`` on one virtual bus and ``recv`` on another on the same channel.
    Returns (timed seconds, frames).
    """
    by_id = {(m.frame_id, bool(m.is_extended_frame)): m for m in contract.db.messages}
    ch = virtual_channel("raw")
    tx = can.Bus(interface="virtual", channel=ch)
    rx = can.Bus(interface="virtual", channel=ch)
    timed = 0.0
    n = 0

    def run(jobs) -> float:
        send, recv, message = tx.send, rx.recv, can.Message
        t0 = time.perf_counter()
        for cm, sig, fid, ext, fd, brs in jobs:
            send(message(arbitration_id=fid, is_extended_id=ext, data=cm.encode(sig), is_fd=fd, bitrate_switch=brs))
            recv(0)
        return time.perf_counter() - t0

    try:
        jobs = []
        for f in can.LogReader(str(log_path)):
            cm = by_id.get((f.arbitration_id, bool(f.is_extended_id)))
            if cm is None or f.is_error_frame or f.is_remote_frame:
                continue
            jobs.append((cm, cm.decode(f.data, decode_choices=False), cm.frame_id, bool(cm.is_extended_frame),
                         bool(f.is_fd), bool(f.bitrate_switch)))
            if len(jobs) >= batch:
                timed += run(jobs)
                n += len(jobs)
                jobs = []
        if jobs:
            timed += run(jobs)
            n += len(jobs)
    finally:
        tx.shutdown()
        rx.shutdown()
    return timed, n


def end_to_end_rows(quick: bool) -> list[dict]:
    from bench.run import runner
    from bench.scenario import load_scenario, override

    combos = [(100, "classic")] if quick else [(100, "classic"), (400, "classic"), (100, "fd"), (400, "fd")]
    duration = 20.0 if quick else None  # None: the paper's 300 s
    rows = []
    for rate, layout in combos:
        s = override(load_scenario("paper-fig6-8"), {"imu.rate_hz": rate, "imu.layout": layout})
        contract = dbc.load(layout)
        with tempfile.TemporaryDirectory(prefix="imu-bench-perf-") as d:
            t0 = time.perf_counter()
            res = runner.run(s, runner.RunOptions(out_dir=Path(d), plot=True, duration_s=duration)).to_json()
            whole_s = time.perf_counter() - t0
            sim_s = res["run"]["wall_s"] * res["run"]["realtime_factor"]
            base_s, n_frames = raw_baseline_wall_s(contract, Path(res["artifacts"]["log"]))
        if n_frames != res["frames"]["recorded"]:  # the baseline must move exactly the run's frames
            raise RuntimeError(f"raw baseline replayed {n_frames} of the run's {res['frames']['recorded']} frames")
        rtf = res["run"]["realtime_factor"]
        base_rtf = sim_s / base_s
        headline = (rate, layout) == (100, "classic")
        met = None
        if headline and not quick:
            met = rtf >= E2E_TARGET_RTF and rtf / base_rtf >= E2E_TARGET_RATIO
        fr = res["frames"]
        rows.append(row(
            "1 end to end", f"paper scenario {sim_s:.0f} s, {rate} Hz, {layout}, recording", rtf, "x real time",
            "the run's own frames: cantools encode + python-can virtual send + recv", base_rtf,
            target=f">= {E2E_TARGET_RTF:.0f} x, ratio >= {E2E_TARGET_RATIO}" if headline else "", met=met,
            note=(f"{n_frames} frames ({fr['imu_sent']} IMU, {fr['ins_received']} INS), verdict {res['verdict']}; "
                  f"the whole run with oracle, timeline.csv, result.json and plot.png: {sim_s / whole_s:.1f} x")))
    return rows


def codec_rows(quick: bool) -> list[dict]:
    n_samples = 2000 if quick else 20000
    repeats = 2 if quick else 3
    rows = []
    for layout in dbc.LAYOUTS:
        c = dbc.load(layout)
        names = c.streams["imu_sample"]
        cms = [c.db.get_message_by_name(n) for n in names]
        sigs = [imu_signals(k) for k in range(n_samples)]
        frames = []
        enc0 = c.encoder()
        for s in sigs:
            frames.extend(enc0.encode_stream("imu_sample", s))
        # cantools gets the same messages: the signals with the E2E fields as our frames carry them
        jobs = [(cm, cm.decode(f.data, decode_choices=False)) for f, cm in zip(frames, cms * n_samples)]
        nf = len(frames)

        def ours_encode():
            enc = c.encoder()
            eb = enc.encode_bytes
            for s in sigs:
                for n in names:
                    eb(n, s)

        def cantools_encode():
            for cm, d in jobs:
                cm.encode(d)

        def ours_check():
            check = c.checker().check
            for f in frames:
                check(f)

        def cantools_decode():
            for f, cm in zip(frames, cms * n_samples):
                cm.decode(f.data)

        t_enc, t_ct_enc = best_wall_s(ours_encode, repeats), best_wall_s(cantools_encode, repeats)
        t_chk, t_ct_dec = best_wall_s(ours_check, repeats), best_wall_s(cantools_decode, repeats)
        what = f"{layout}, the {len(names)} imu_sample message{'s' if len(names) > 1 else ''}"
        rows.append(row("2 codec", f"encode with E2E counter and CRC, {what}", nf / t_enc, "frames/s",
                         "cantools Message.encode, same messages (counter and CRC as plain signals)", nf / t_ct_enc,
                         note=f"dbc Encoder.encode_bytes, {n_samples} samples, best of {repeats}"))
        rows.append(row("2 codec", f"decode and check (CRC, counter, length), {what}", nf / t_chk, "frames/s",
                         "cantools Message.decode, same frames (no check)", nf / t_ct_dec,
                         note=f"dbc Checker.check, {n_samples} samples, best of {repeats}"))
    return rows


def shim_rows(quick: bool) -> list[dict]:
    from dut_shim import benchmark

    rows = []
    for r in benchmark.run_benchmark(quick):
        name = r["name"]
        if not name.endswith(("us_per_sample", "us_per_sample_without_publishing")):
            continue  # samples_per_s repeats us_per_sample
        layout = name.split(".")[1]
        publishing = not name.endswith("without_publishing")
        headline = layout == "classic" and publishing
        met = (r["value"] <= benchmark.TARGET_US) if headline and not quick else None
        rows.append(row("3 DUT shim", f"receive + check + align{' + publish' if publishing else ''}, {layout}",
                         r["value"], "us/sample", "dbc codec's check of the same frames", r["baseline"],
                         better=LOWER, target=f"<= {benchmark.TARGET_US:g} us" if headline else "", met=met,
                         note="dut_shim.benchmark, stationary IMU at 100 Hz through WAIT, COARSE and FINE"))
    return rows
