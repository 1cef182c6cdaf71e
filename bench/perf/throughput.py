"""Cases 1-3 of ``imu-bench perf``: how fast frames go, in one process.

1. end to end: the paper's scenario (300 s) at 100 and 400 Hz, both layouts, recording on;
   real-time factor of the runner's loop (the in-memory transport) against the raw baseline:
   *the run's own frames*, read back from its recording, encoded with cantools
   (``Message.encode``) and passed through python-can's virtual bus (``send`` + ``recv``),
   nothing else; for 100 Hz classic also results only and over python-can's virtual bus;
2. the codec: frames/s of encode-with-E2E and of decode-and-check against plain cantools
   ``Message.encode`` and ``Message.decode`` of the same messages, the generated check against
   the step-by-step ``Checker.check_reference``, and the check without decoding (``check_raw``,
   what the DUT uses);
3. the DUT shim: microseconds per IMU sample against the codec's check of the same frames
   (``dut_shim.benchmark``), with the target its share of the loop's 250x budget;

(the emulator's own benchmark is :mod:`bench.perf.emulator`).
"""

from __future__ import annotations

import tempfile
import time
from pathlib import Path

import can

import dbc
from bench.perf.rows import LOWER, best_wall_s, imu_signals, row, virtual_channel

E2E_TARGET_RTF = 250.0  # issue 19: the paper's scenario, 100 Hz classic, recording on
E2E_TARGET_RATIO = 2.0  # ... and at least twice the same-run raw baseline
E2E_TARGET_LEAN_RTF = 500.0  # ... results only (no recording, no plot), for campaigns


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


def _e2e_run(s, **opts) -> tuple[dict, float]:
    """One in-process run of ``s`` in a temporary directory: (result.json, whole wall time)."""
    from bench.run import runner

    with tempfile.TemporaryDirectory(prefix="imu-bench-perf-") as d:
        t0 = time.perf_counter()
        res = runner.run(s, runner.RunOptions(out_dir=Path(d), **opts)).to_json()
        whole_s = time.perf_counter() - t0
        base = None
        if res["artifacts"]["log"] is not None and Path(res["artifacts"]["log"]).exists():
            contract = dbc.load(s.imu.layout)
            base = raw_baseline_wall_s(contract, Path(res["artifacts"]["log"]))
        return res, whole_s, base


def _us_per_sample(res: dict) -> float:
    return res["run"]["wall_s"] / res["frames"]["imu_samples_expected"] * 1e6


def end_to_end_rows(quick: bool) -> list[dict]:
    """Case 1: the lock-step loop (the in-memory transport, the default) on the paper's scenario.

    For each combination a run with recording (and plot), against the raw baseline of its own
    frames; for the headline (100 Hz classic) also the results-only run (no recording, no plot)
    and the same run over python-can's virtual bus (``-i virtual``), and a run without the DUT,
    which says how much of the loop is the DUT's own work (the reason given when a target is missed).
    """
    from bench.scenario import load_scenario, override

    combos = [(100, "classic")] if quick else [(100, "classic"), (400, "classic"), (100, "fd"), (400, "fd")]
    # None: the paper's 300 s; quick (no target judged): 10 s, 1,000 samples and about 7,000 frames at
    # 100 Hz, each of the four runs still a real rate over the whole loop and its fixed costs
    duration = 10.0 if quick else None
    rows = []
    for rate, layout in combos:
        s = override(load_scenario("paper-fig6-8"), {"imu.rate_hz": rate, "imu.layout": layout})
        res, whole_s, (base_s, n_frames) = _e2e_run(s, plot=True, duration_s=duration)
        if n_frames != res["frames"]["recorded"]:  # the baseline must move exactly the run's frames
            raise RuntimeError(f"raw baseline replayed {n_frames} of the run's {res['frames']['recorded']} frames")
        sim_s = res["run"]["wall_s"] * res["run"]["realtime_factor"]
        rtf = res["run"]["realtime_factor"]
        base_rtf = sim_s / base_s
        headline = (rate, layout) == (100, "classic")
        judged = headline and not quick
        fr = res["frames"]
        what = f"paper scenario {sim_s:.0f} s, {rate} Hz, {layout}"
        base_what = "the run's own frames: cantools encode + python-can virtual send + recv"
        note = (f"{n_frames} frames ({fr['imu_sent']} IMU, {fr['ins_received']} INS), verdict {res['verdict']}; "
                f"the whole run with oracle, timeline.csv, result.json and plot.png: {sim_s / whole_s:.1f} x")
        if not headline:
            rows.append(row("1 end to end", f"{what}, recording", rtf, "x real time", base_what, base_rtf, note=note))
            continue
        # the headline's reason, met or missed: where the loop's time goes (a run without the DUT)
        bare, _w, _b = _e2e_run(s, plot=False, duration_s=duration, dut="external", results_only=True)
        lean, lean_whole_s, _b = _e2e_run(s, plot=False, duration_s=duration, results_only=True)
        virt, _w, _b = _e2e_run(s, plot=False, duration_s=duration, transport="virtual")
        loop_us, bare_us = _us_per_sample(res), _us_per_sample(bare)
        lean_us = _us_per_sample(lean)
        dut_us = max(0.0, lean_us - bare_us)
        where = (f"loop {loop_us:.1f} us/sample: the DUT shim (its receive and tick, and the monitor's checks of "
                 f"its INS frames) about {dut_us:.1f} us "
                 f"(a results-only run without the DUT: {bare_us:.1f} us, {bare['run']['realtime_factor']:.0f} x), "
                 f"recording about {max(0.0, loop_us - lean_us):.1f} us")
        met = None
        if judged:
            met = rtf >= E2E_TARGET_RTF and rtf / base_rtf >= E2E_TARGET_RATIO
        reason = "" if met is None else ("met; " if met else "missed: ") + where
        rows.append(row("1 end to end", f"{what}, recording", rtf, "x real time", base_what, base_rtf,
                        target=f">= {E2E_TARGET_RTF:.0f} x, ratio >= {E2E_TARGET_RATIO:g}", met=met,
                        note=f"{reason}; {note}" if reason else note))
        lean_rtf = lean["run"]["realtime_factor"]
        lean_met = lean_rtf >= E2E_TARGET_LEAN_RTF if judged else None
        lean_reason = "" if lean_met is None else ("met; " if lean_met else "missed: ") + (
            f"loop {lean_us:.1f} us/sample, the DUT shim about {dut_us:.1f} us of it")
        rows.append(row("1 end to end", f"{what}, results only (no recording, no plot)", lean_rtf, "x real time",
                        base_what + " (of the recorded run)", base_rtf,
                        target=f">= {E2E_TARGET_LEAN_RTF:.0f} x", met=lean_met,
                        note=(f"{lean_reason}; " if lean_reason else "") + f"verdict {lean['verdict']} "
                             f"(recorded run: {res['verdict']}); whole run {sim_s / lean_whole_s:.1f} x"))
        rows.append(row("1 end to end", f"{what}, recording, over python-can's virtual bus (-i virtual)",
                        virt["run"]["realtime_factor"], "x real time", "the same run over the in-memory transport",
                        rtf, note="the bytes are the same (tests/bench/test_memory_transport.py); the bus deep-copies "
                                  "every frame for every receiver and the monitor and recorder go frame by frame"))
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

        def ours_check_raw():
            check = c.checker().check_raw
            for f in frames:
                check(f)

        def reference_check():
            check = c.checker().check_reference
            for f in frames:
                check(f)

        t_enc, t_ct_enc = best_wall_s(ours_encode, repeats), best_wall_s(cantools_encode, repeats)
        t_chk, t_ct_dec = best_wall_s(ours_check, repeats), best_wall_s(cantools_decode, repeats)
        t_raw, t_ref = best_wall_s(ours_check_raw, repeats), best_wall_s(reference_check, repeats)
        what = f"{layout}, the {len(names)} imu_sample message{'s' if len(names) > 1 else ''}"
        us = lambda t: f"{t / nf * 1e6:.2f} us/frame"  # noqa: E731 - the per-frame figure of a note
        rows.append(row("2 codec", f"encode with E2E counter and CRC, {what}", nf / t_enc, "frames/s",
                         "cantools Message.encode, same messages (counter and CRC as plain signals)", nf / t_ct_enc,
                         note=f"dbc Encoder.encode_bytes, {n_samples} samples, best of {repeats}"))
        rows.append(row("2 codec", f"decode and check (CRC, counter, length), {what}", nf / t_chk, "frames/s",
                         "cantools Message.decode, same frames (no check)", nf / t_ct_dec,
                         note=f"dbc Checker.check (generated per message), {us(t_chk)} against {us(t_ct_dec)}; "
                              f"{n_samples} samples, best of {repeats}"))
        rows.append(row("2 codec", f"decode and check, generated against step by step, {what}", nf / t_chk,
                         "frames/s", "dbc Checker.check_reference, same frames (the reference loops, one step at a time)",
                         nf / t_ref, note=f"{us(t_chk)} against {us(t_ref)}"))
        rows.append(row("2 codec", f"check without decoding (the DUT's receive path), {what}", nf / t_raw, "frames/s",
                         "cantools Message.decode, same frames (no check)", nf / t_ct_dec,
                         note=f"dbc Checker.check_raw, {us(t_raw)} against {us(t_ct_dec)}"))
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
                         note="dut_shim.benchmark, stationary IMU at 100 Hz through WAIT, COARSE and FINE"
                              + (f"; target: {benchmark.TARGET_WHY}" if headline else "")))
    return rows
