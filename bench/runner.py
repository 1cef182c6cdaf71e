"""The one place that runs a scenario: emulator -> frames -> DUT shim -> INS frames -> bench.

Two modes, same outputs (frames log, truth.csv, manifest.json, timeline.csv, result.json,
plot.png):
- in one process over python-can's ``virtual`` interface, lock-step on the IMU time base:
  deterministic and as fast as possible (the default);
- across processes on any python-can interface (``-i socketcan -c vcan0``): the emulator and
  the DUT shim run as separate OS processes paced at ``speed`` x real time, the bench records
  the bus and judges. ``dut="external"`` leaves the DUT out, for a real INS computer.
"""

from __future__ import annotations

import datetime as _dt
import json
import math
import os
import signal
import subprocess
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

import can
import numpy as np

import dbc
from bench import wiring
from bench.buses import BusSpec, open_recording_bus, rx_dropped_frames, unique_virtual_channel
from bench.errors import BenchError, BusError, InputError
from bench.monitor import Monitor
from bench.recorder import Manifest, Recorder, StopSignals, TruthWriter
from bench.report import Timeline, plot_run, summary_table, write_json, write_timeline

CHUNK_SAMPLES = 4096


@dataclass
class RunOptions:
    out_dir: Path
    bus: BusSpec | None = None  # None: in-process virtual bus, lock-step
    speed: float = 1.0
    dut: str = "shim"  # "shim" or "external"
    log_name: str = "frames.log"
    progress: bool = False
    plot: bool = True
    duration_s: float | None = None  # default: the scenario's end
    startup_timeout_s: float = 30.0
    extra_manifest: dict = field(default_factory=dict)
    # in-process only: build the DUT from (ShimConfig, contract, tx_bus) instead of dut_shim.Shim,
    # e.g. a deliberately wrong DUT in the tests that prove the verdict can fail
    shim_factory: object = None


class RunInterrupted(BenchError):
    """The run was stopped by SIGINT or SIGTERM; what was recorded is kept."""

    def __init__(self, signal_name: str, out_dir: Path):
        super().__init__(f"run interrupted by {signal_name}; recording kept in {out_dir}")
        self.signal_name = signal_name
        self.exit_status = 130 if signal_name == "SIGINT" else 143


def default_out_dir(name: str) -> Path:
    stamp = _dt.datetime.now().strftime("%Y%m%d-%H%M%S")
    return Path("runs") / f"{name}-{stamp}"


class _Progress:
    def __init__(self, enabled: bool, total: int, desc: str):
        self.bar = None
        if enabled:
            from tqdm import tqdm

            # delay: runs shorter than a couple of seconds never show a bar
            self.bar = tqdm(total=total, desc=desc, unit="sample", unit_scale=True, delay=2.0, leave=False,
                            file=sys.stderr, dynamic_ncols=True)

    def update(self, n: int) -> None:
        if self.bar is not None:
            self.bar.update(n)

    def close(self) -> None:
        if self.bar is not None:
            self.bar.close()


def _manifest_content(scenario, contract, opts: RunOptions, mode: str) -> dict:
    return {
        "scenario": scenario.name,
        "scenario_source": str(getattr(scenario, "source", "") or ""),
        "scenario_data": scenario.to_dict(),
        "seed": scenario.run.seed,
        "mode": mode,
        "interface": opts.bus.describe() if opts.bus else "virtual (in-process, lock-step)",
        "speed": opts.speed if opts.bus else None,
        "dut": opts.dut,
        "layout": contract.layout,
        "dbc": {contract.path.name: contract.sha256},
        "log": opts.log_name,
        "faults": [],
        **opts.extra_manifest,
    }


def run(scenario, opts: RunOptions) -> dict:
    """Run a scenario and write every artifact; returns the result dictionary (result.json)."""
    contract = dbc.load(scenario.imu.layout)
    out = Path(opts.out_dir)
    out.mkdir(parents=True, exist_ok=True)
    if opts.bus is None:
        return _run_in_process(scenario, contract, out, opts)
    return _run_across_processes(scenario, contract, out, opts)


def _end_samples(scenario, opts: RunOptions) -> int:
    t_end = opts.duration_s if opts.duration_s is not None else wiring.run_end_s(scenario)
    return int(round(t_end * scenario.imu.rate_hz))


def _run_in_process(scenario, contract, out: Path, opts: RunOptions) -> dict:
    import emulator
    import dut_shim

    rate = float(scenario.imu.rate_hz)
    n_total = _end_samples(scenario, opts)
    imu_cfg = wiring.imu_config(scenario)
    shim_cfg = wiring.shim_config(scenario)
    gen = emulator.ImuGenerator(imu_cfg, np.random.default_rng(scenario.run.seed))
    manifest = Manifest(out / "manifest.json", _manifest_content(scenario, contract, opts, "in-process"))
    faults = wiring.faults(scenario, contract, manifest)  # a bad [[faults]] table fails before any bus exists
    channel = unique_virtual_channel()
    imu_bus = can.Bus(interface="virtual", channel=channel, preserve_timestamps=True)
    dut_bus = can.Bus(interface="virtual", channel=channel, preserve_timestamps=True, receive_own_messages=True)
    tx = emulator.Transmitter(imu_bus, contract, imu_cfg, faults=faults)
    make_shim = opts.shim_factory or (lambda cfg, c, bus: dut_shim.Shim(cfg, c, tx_bus=bus))
    shim = make_shim(shim_cfg, contract, dut_bus) if opts.dut == "shim" else None
    truth = _TruthRing()
    timeline = Timeline()
    monitor = Monitor(contract, rate, truth.at, on_row=timeline.add)
    recorder = Recorder(out / opts.log_name)
    truth_writer = TruthWriter(out / "truth.csv")
    progress = _Progress(opts.progress, n_total, scenario.name)
    imu_sent = 0
    t_wall0 = time.perf_counter()
    interrupted = None
    try:
        with StopSignals() as stop:
            done = 0
            while done < n_total and not stop.stopped:
                chunk = gen.next_chunk(min(CHUNK_SAMPLES, n_total - done))
                truth.add(chunk)
                truth_writer.write_chunk(chunk)
                recv = dut_bus.recv
                rec_frame = recorder.on_frame
                mon_frame = monitor.on_frame
                for i in range(len(chunk.k)):
                    t = float(chunk.t_s[i])
                    frames = tx.frames_for_sample(chunk, i)
                    tx.send(frames)  # retries a full queue to the deadline, counts drops
                    imu_sent += len(frames)
                    # the virtual bus delivers synchronously: exactly these frames wait on the DUT's bus
                    for _ in range(len(frames)):
                        m = recv(0)
                        if m is None:  # a frame the transmitter had to drop
                            break
                        rec_frame(m)
                        mon_frame(m)
                        if shim is not None:
                            shim.on_frame(m, t)
                    if shim is not None:
                        # the DUT's own INS frames come back on its bus (receive_own_messages)
                        for _ in range(len(shim.tick(t))):
                            m = recv(0)
                            if m is None:
                                break
                            rec_frame(m)
                            mon_frame(m)
                    if stop.stopped:
                        break
                # nothing else may be pending; the emulator's bus also receives the INS frames, unread
                m = recv(0)
                while m is not None:
                    rec_frame(m)
                    mon_frame(m)
                    m = recv(0)
                while imu_bus.recv(0) is not None:
                    pass
                done += len(chunk.k)
                progress.update(len(chunk.k))
            if stop.stopped:
                interrupted = stop.signal_name
    finally:
        progress.close()
        recorder.close()
        truth_writer.close()
        imu_bus.shutdown()
        dut_bus.shutdown()
    wall_s = time.perf_counter() - t_wall0
    monitor.flush()
    dut_counts = wiring.shim_counters(shim) if shim is not None else None
    extra = {"wall_s": wall_s, "realtime_factor": (n_total / rate) / wall_s if wall_s > 0 else math.inf,
             "imu_sent": imu_sent, "tx": wiring.tx_stats(tx), "faults_list": faults,
             "imu_samples_expected": n_total, "t_expected_s": n_total / rate,
             "rx_dropped_frames": None,  # lock-step: nothing to be late, no queue
             **_lock_step_lateness()}
    return _finish(scenario, contract, out, opts, manifest, monitor, timeline, recorder, dut_counts, extra, interrupted)


def _lock_step_lateness() -> dict:
    from bench import run_facts

    return run_facts.not_measured()


class _TruthRing:
    """The truth of recent samples (two chunks back), for the monitor's error computation."""

    def __init__(self):
        self._chunks = []

    def add(self, chunk) -> None:
        self._chunks.append(chunk)
        if len(self._chunks) > 2:
            self._chunks.pop(0)

    def at(self, k: int) -> tuple[float, float, float]:
        for c in reversed(self._chunks):
            i = int(k - c.k[0])
            if 0 <= i < len(c.k):
                return float(c.truth_roll_rad[i]), float(c.truth_pitch_rad[i]), float(c.truth_heading_rad[i])
        c = self._chunks[-1] if k > self._chunks[-1].k[-1] else self._chunks[0]
        i = -1 if k > c.k[-1] else 0
        return float(c.truth_roll_rad[i]), float(c.truth_pitch_rad[i]), float(c.truth_heading_rad[i])


class _TruthSeries:
    """The whole truth series, generated by the bench from the scenario and seed (cross-process runs)."""

    def __init__(self, scenario, n_total: int):
        import emulator

        gen = emulator.ImuGenerator(wiring.imu_config(scenario), np.random.default_rng(scenario.run.seed))
        parts = []
        done = 0
        while done < n_total:
            c = gen.next_chunk(min(65536, n_total - done))
            parts.append(np.column_stack([c.truth_roll_rad, c.truth_pitch_rad, c.truth_heading_rad]).astype(np.float64))
            done += len(c.k)
        self.k0 = 1
        self.values = np.concatenate(parts) if parts else np.zeros((0, 3))

    def at(self, k: int) -> tuple[float, float, float]:
        i = min(max(int(k) - self.k0, 0), len(self.values) - 1)
        r, p, h = self.values[i]
        return float(r), float(p), float(h)


def _spawn(cmd: list[str], log_path: Path) -> subprocess.Popen:
    f = open(log_path, "w")
    try:
        return subprocess.Popen(cmd, stdout=f, stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL,
                                start_new_session=True)
    finally:
        f.close()


def _console_script(name: str) -> str:
    exe = Path(sys.executable).with_name(name)
    return str(exe) if exe.exists() else name


def _stop_process(p: subprocess.Popen, sig=signal.SIGINT, timeout_s: float = 10.0) -> int | None:
    if p.poll() is None:
        try:
            p.send_signal(sig)
            p.wait(timeout=timeout_s)
        except subprocess.TimeoutExpired:
            p.kill()
            p.wait(timeout=5)
    return p.returncode


# After the emulator exits, the IMU stream counts as ended once the bench has read its last
# sample, or once no IMU frame has been read for this long (wall seconds): the frames still in the
# receive queue are read first, so a bench that fell behind never cuts its own run short.
IMU_QUIET_S = 2.0


def _run_across_processes(scenario, contract, out: Path, opts: RunOptions) -> dict:
    from bench import run_facts

    rate = float(scenario.imu.rate_hz)
    n_total = _end_samples(scenario, opts)
    t_end = n_total / rate
    if scenario.faults:
        raise InputError(f"{scenario.name}: [[faults]] are injected by the in-process runner only; "
                         "run without -i/-c, or remove the [[faults]] tables for a run across processes")
    spec = opts.bus.resolved()
    spec = BusSpec(spec.interface, spec.channel, spec.bitrate, spec.data_bitrate, contract.is_fd, spec.extra)
    bus = open_recording_bus(spec)
    manifest = Manifest(out / "manifest.json", _manifest_content(scenario, contract, opts, "across-processes"))
    imu_json = out / "emulator-config.json"
    imu_json.write_text(json.dumps(wiring.imu_config(scenario).to_dict(), indent=2) + "\n")
    procs: dict[str, subprocess.Popen] = {}
    fd_flag = ["--fd"] if contract.is_fd else []
    truth = _TruthSeries(scenario, n_total)
    timeline = Timeline()
    monitor = Monitor(contract, rate, truth.at, on_row=timeline.add, measure_output_lag=True)
    recorder = Recorder(out / opts.log_name)
    progress = _Progress(opts.progress, n_total, scenario.name)
    interrupted = None
    dut_counts = None
    ended_by = "interrupted"
    em_status = None
    cpu0 = run_facts.cpu_times()
    t_wall0 = time.perf_counter()
    try:
        with StopSignals() as stop:
            if opts.dut == "shim":
                shim_json = out / "dut-config.json"
                shim_json.write_text(json.dumps(wiring.shim_config(scenario).to_dict(), indent=2) + "\n")
                cmd = [_console_script("dut-shim"), "--config", str(shim_json), *spec.cli_args(), *fd_flag,
                       "--layout", contract.layout, "--speed", repr(opts.speed),
                       "--summary", str(out / "dut-summary.json"), "--ready-file", str(out / "dut.ready")]
                procs["dut"] = _spawn(cmd, out / "dut-shim.out")
                _wait_ready(procs["dut"], out / "dut.ready", out / "dut-shim.out", opts.startup_timeout_s, "dut-shim")
            cmd = [_console_script("imu-emulator"), "--config", str(imu_json), *spec.cli_args(), *fd_flag,
                   "--layout", contract.layout, "--speed", repr(opts.speed), "--seed", str(scenario.run.seed),
                   "--duration", repr(t_end), "--summary", str(out / "emulator-summary.json")]
            procs["emulator"] = _spawn(cmd, out / "emulator.out")
            em = procs["emulator"]
            t_wall_start = time.monotonic()
            last_seen = 0
            imu_done_at = None
            last_imu_rx = last_output_rx = t_wall_start
            k_output = -1
            counts = monitor.counts
            # a hard deadline: the IMU's own duration at the pacing speed, plus start-up slack
            hard_deadline = time.monotonic() + t_end / opts.speed * 1.5 + opts.startup_timeout_s + 10.0
            while not stop.stopped:
                m = bus.recv(timeout=0.05)
                now = time.monotonic()
                if m is not None:
                    n_imu = counts.imu_frames
                    recorder.on_frame(m)
                    monitor.on_frame(m)
                    if counts.imu_frames != n_imu:
                        last_imu_rx = now
                    row = monitor.last_row
                    if row is not None and row.k > k_output:  # the DUT's outputs advanced (not a repeat)
                        k_output, last_output_rx = row.k, now
                    seen = counts.imu_samples_seen
                    if seen - last_seen >= 256:
                        progress.update(seen - last_seen)
                        last_seen = seen
                    if monitor.last_row is not None and monitor.last_row.k >= n_total:
                        # the DUT's output for the IMU's last sample is in: the run is over. What a
                        # DUT says after its input stops (a timeout FAULT) is not part of the run.
                        ended_by = "last output"
                        break
                if now > hard_deadline:
                    # the facts so far are kept: the run is judged incomplete, not lost
                    ended_by = f"hard deadline ({hard_deadline - t_wall_start:.0f} s)"
                    break
                if em.poll() is not None:
                    # the IMU is done once the bench has read its last sample (or its stream has been
                    # quiet for IMU_QUIET_S: the rest was lost); then the DUT has one INS cycle (in bus
                    # time) after its latest new output to publish the next, checked on every frame: a
                    # DUT that lags behind on a loaded host still delivers its outputs for the run's
                    # samples, while one that keeps publishing the same state must not keep the run open
                    if imu_done_at is None:
                        k_latest = monitor.k_imu_latest
                        if (k_latest is not None and k_latest >= n_total) or now - last_imu_rx > IMU_QUIET_S:
                            imu_done_at = now
                    elif now - max(imu_done_at, last_output_rx) > max(0.5, 0.3 / max(opts.speed, 1e-6)):
                        ended_by = "emulator ended"
                        break
                if "dut" in procs and procs["dut"].poll() is not None and em.poll() is None:
                    raise BusError(f"dut-shim exited early with status {procs['dut'].returncode}: "
                                   f"{_last_line(out / 'dut-shim.out')}")
            if ended_by == "last output" and not stop.stopped:
                _drain_after_last_output(em, bus, recorder, monitor)
            if stop.stopped:
                interrupted = stop.signal_name
    finally:
        progress.close()
        # the emulator's own exit status if it ended by itself; one the bench stops (after its last
        # sample, or on an interrupt) may die of that SIGINT while exiting: not an emulator failure
        em_status = procs["emulator"].poll() if "emulator" in procs else None
        for name in ("emulator", "dut"):
            if name in procs:
                _stop_process(procs[name])
        recorder.close()
        rx_dropped = rx_dropped_frames(bus)
        bus.shutdown()
    wall_s = time.perf_counter() - t_wall0
    monitor.flush()
    dut_summary = _read_json(out / "dut-summary.json")
    if dut_summary:
        dut_counts = dut_summary.get("counters")
    em_summary = _read_json(out / "emulator-summary.json")
    extra = {"wall_s": wall_s, "imu_sent": em_summary.get("frames_sent"), "tx": em_summary,
             "imu_samples_expected": n_total, "ended_by": ended_by, "t_expected_s": t_end,
             # the IMU time the bench's recording reached (its newest sample), whatever the DUT's outputs say
             "imu_t_end_s": monitor.k_imu_latest / rate if monitor.k_imu_latest is not None else 0.0,
             "emulator_exit_status": em_status, "emulator_error": None,
             "rx_dropped_frames": rx_dropped, "speed": opts.speed,
             **run_facts.lateness(em_summary, dut_summary, monitor.output_lags_s, opts.speed, rate),
             **run_facts.cpu_used(cpu0, run_facts.cpu_times(), wall_s, n_total / rate)}
    if em_status not in (0, None) and not interrupted:
        extra["emulator_error"] = f"imu-emulator ended with status {em_status}: {_last_line(out / 'emulator.out')}"
    return _finish(scenario, contract, out, opts, manifest, monitor, timeline, recorder, dut_counts, extra, interrupted)


EMULATOR_EXIT_GRACE_S = 5.0  # wall seconds for an emulator past its last sample to exit by itself
DRAIN_S = 2.0  # wall seconds at most to read what is already queued after the last output


def _drain_after_last_output(em, bus, recorder, monitor) -> None:
    """The DUT's output for the last sample can overtake the emulator's last frames (a status frame
    sent just after the sample's): let the emulator finish (it then writes its summary, instead of
    dying of the bench's SIGINT), and read what is queued. The DUT's outputs from here on are
    recorded and counted but not judged (a DUT whose input stopped may time out)."""
    try:
        em.wait(timeout=EMULATOR_EXIT_GRACE_S)
    except subprocess.TimeoutExpired:
        pass
    monitor.freeze_outputs()
    t_stop = time.monotonic() + DRAIN_S
    while time.monotonic() < t_stop:
        m = bus.recv(timeout=0)
        if m is None:
            break
        recorder.on_frame(m)
        monitor.on_frame(m)


def _read_json(path: Path) -> dict:
    try:
        return json.loads(path.read_text())
    except (OSError, ValueError):
        return {}


def _last_line(path: Path) -> str:
    try:
        lines = [ln for ln in path.read_text(errors="replace").splitlines() if ln.strip()]
    except OSError:
        return "(no output)"
    return lines[-1] if lines else "(no output)"


def _wait_ready(p: subprocess.Popen, ready: Path, log: Path, timeout_s: float, what: str) -> None:
    t0 = time.monotonic()
    while not ready.exists():
        if p.poll() is not None:
            raise BusError(f"{what} exited with status {p.returncode}: {_last_line(log)}")
        if time.monotonic() - t0 > timeout_s:
            raise BusError(f"{what} did not become ready within {timeout_s:.0f} s: {_last_line(log)}")
        time.sleep(0.02)


def _minimal_incomplete_guard(result: dict, extra: dict, faults_injected: bool, ins_cycle_s: float = 0.1,
                              dt_s: float = 0.01) -> None:
    """Stop-gap until the full verdict logic lands (issue 12): a run that lost data cannot pass.
    (Frames and samples the scenario's own [[faults]] drop or hold back are the stimulus, not a
    loss of the bench.)"""
    f = result["frames"]
    why = [f"{n} {what}" for n, what in (
        (0 if faults_injected else f["bench_imu_samples_missing"], f"of {f['imu_samples_expected']} expected IMU samples never reached the bench"),
        (0 if faults_injected else f["bench_imu_frames_missing"] or 0, f"of {f['imu_sent']} IMU frames sent never reached the bench"),
        (f["rx_dropped_frames"] or 0, "frames dropped by the kernel before the bench read them")) if n]
    if extra.get("emulator_error"):
        why.append(extra["emulator_error"])
    t_expected = extra.get("t_expected_s")
    # the DUT publishes once per INS cycle, for the latest sample before its tick: its last output
    # refers to a sample within one cycle plus one IMU period of the end
    if not faults_injected and t_expected and result["t_end_s"] < t_expected - ins_cycle_s - dt_s - 1e-9:
        why.append(f"the DUT's last output is for t = {result['t_end_s']:.2f} s of the {t_expected:.2f} s asked")
    if why and result["verdict"] in ("pass", "fail"):
        result["verdict"] = "inconclusive"
        result["reasons"] = [f"incomplete: {w}" for w in why] + result["reasons"]


def _finish(scenario, contract, out, opts, manifest, monitor, timeline, recorder, dut_counts, extra, interrupted):
    from bench import oracle, run_facts

    fault_list = extra.pop("faults_list", None)
    cols = timeline.columns()
    t = cols["t_s"]
    pred = tol = None
    if len(t):
        pred = oracle.predict(scenario, t)
        tol = oracle.tolerance(scenario, t)
    write_timeline(out / "timeline.csv", cols, pred, tol)
    last = monitor.last_row
    state = monitor.last_state
    align_state = "none" if state is None else {0: "wait", 1: "coarse", 2: "fine", 3: "aligned", 4: "fault"}.get(state["AlignState"], "unknown")
    mc = monitor.counts
    crc_errors = sum(c.bad_crc for n, c in mc.by_message.items() if contract.spec(n).stream.startswith("imu"))
    counter_errors = sum(c.counter_errors for n, c in mc.by_message.items() if contract.spec(n).stream.startswith("imu"))
    frames = run_facts.frame_counters(mc, int(extra.get("imu_samples_expected") or _end_samples(scenario, opts)),
                            extra.get("imu_sent"), dut_counts, crc_errors, counter_errors, recorder.frames,
                            extra.get("rx_dropped_frames"))
    result = {
        "scenario": scenario.name,
        "verdict": "unjudged",
        "t_end_s": float(last.t_s) if last else 0.0,
        "alignment_state": align_state,
        "truth": None, "estimate": None, "error": None, "predicted": None, "tolerance": None,
        "frames": frames,
        "artifacts": {"log": str(out / opts.log_name), "timeline": str(out / "timeline.csv"),
                      "plot": str(out / "plot.png"), "manifest": str(out / "manifest.json"),
                      "truth": str(out / "truth.csv") if (out / "truth.csv").exists() else None},
        "reasons": [],
        "run": {k: v for k, v in extra.items() if k != "tx"},
        "dut_counters": dut_counts,
        "states": [{"t_s": ts, "state": s} for ts, s in monitor.states_seen],
    }
    if last is not None:
        i = len(t) - 1
        result["truth"] = {"roll_rad": last.truth_roll_rad, "pitch_rad": last.truth_pitch_rad, "heading_rad": last.truth_heading_rad}
        result["estimate"] = {"roll_rad": last.roll_rad, "pitch_rad": last.pitch_rad, "heading_rad": last.heading_rad}
        result["error"] = {"roll_rad": last.roll_err_rad, "pitch_rad": last.pitch_err_rad, "heading_rad": last.heading_err_rad,
                           "heading_inst_rad": last.heading_inst_err_rad}
        result["predicted"] = {a: float(np.broadcast_to(getattr(pred, f"{a}_err_rad"), t.shape)[i]) for a in ("roll", "pitch", "heading")}
        result["predicted"] = {f"{a}_rad": v for a, v in result["predicted"].items()}
        result["tolerance"] = {f"{a}_rad": float(np.broadcast_to(getattr(tol, f"{a}_rad"), t.shape)[i]) for a in ("roll", "pitch", "heading")}
    if interrupted:
        result["verdict"] = "interrupted"
        result["reasons"].append(f"run interrupted by {interrupted}")
    elif last is None:
        result["verdict"] = "fail"
        result["reasons"].append("no INS attitude output was received")
    else:
        v = oracle.judge(scenario, result["error"], timeline=cols, alignment_state=align_state)
        result["verdict"] = "pass" if v.passed else "fail"
        result["reasons"] = list(v.reasons)
    _minimal_incomplete_guard(result, extra, faults_injected=bool(fault_list),
                              ins_cycle_s=contract.stream_messages("ins_attitude")[0].cycle_time_ms / 1000.0,
                              dt_s=1.0 / float(scenario.imu.rate_hz))
    write_json(out / "result.json", result)
    if opts.plot and len(t):
        from bench.oracle import paper_marks

        plot_run(out / "plot.png", cols, pred, tol, title=f"{scenario.name}: alignment errors (estimate minus truth)",
                 marks=paper_marks(scenario))
    manifest.finish("interrupted" if interrupted else "complete", frames_recorded=recorder.frames,
                    interrupted_by=interrupted, verdict=result["verdict"], faults=wiring.fault_records(fault_list))
    if interrupted:
        raise RunInterrupted(interrupted, out)
    return result
