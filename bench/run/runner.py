"""The one place that runs a scenario: emulator -> frames -> DUT shim -> INS frames -> bench.

Two modes, same outputs (frames log, truth.csv, manifest.json, timeline.csv, result.json,
plot.png; a results-only run, for campaigns, writes no frames log and no plot):
- in one process, lock-step on the IMU time base: deterministic and as fast as possible (the
  default), over the in-memory transport (bench.run.memory: python-can's virtual bus bit for bit,
  without the bus) or, with ``transport="virtual"`` (``-i virtual``), over python-can's
  ``virtual`` interface;
- across processes on any python-can interface (``-i socketcan -c vcan0``): the emulator and
  the DUT shim run as separate OS processes paced at ``speed`` x real time, the bench records
  the bus and judges. ``dut="external"`` leaves the DUT out, for a real INS computer.
"""

from __future__ import annotations

import datetime as _dt
import math
import time
from pathlib import Path

import can
import numpy as np

import dbc
from bench.errors import BenchError, InputError
from bench.report.artifacts import Timeline
from bench.run import facts as run_facts
from bench.run import wiring
from bench.run.buses import unique_virtual_channel
from bench.run.finalise import finalise
from bench.run.lockstep import VirtualBusTransport, emulator_steps, run_lockstep
from bench.run.memory import MemoryTransport
from bench.run.monitor_block import BlockMonitor
from bench.run.monitor import Monitor
from bench.run.options import Progress, RunInterrupted, RunOptions, ShimFactory, end_samples, manifest_content
from bench.run.processes import run_across_processes
from bench.run.recorder import IN_PROCESS_CHANNEL, Manifest, NullRecorder, Recorder, StopSignals, TruthWriter
from bench.run.result import RunResult

__all__ = ["CHUNK_SAMPLES", "RunInterrupted", "RunOptions", "RunResult", "ShimFactory", "default_out_dir", "run"]

CHUNK_SAMPLES = 4096
TRANSPORTS = ("memory", "virtual")  # in process: bench.run.memory, or python-can's virtual bus


def default_out_dir(name: str, root: Path = Path("runs")) -> Path:
    """A new directory ``runs/<name>-<timestamp>-<n>``, made here: two runs never share one."""
    from bench.store.rundir import default_run_dir

    return default_run_dir(root, name, _dt.datetime.now().strftime("%Y%m%d-%H%M%S"))


def run(scenario, opts: RunOptions) -> RunResult:
    """Run a scenario and write every artifact; returns its :class:`RunResult` (``to_json()`` is result.json).

    The run directory is claimed first (bench.store.rundir.claim: made or taken, locked for the whole
    run, a previous run refused unless ``opts.force``). From then on SIGINT / SIGTERM only set a
    flag: the loop stops at its next sample and the finalisation marks the run "interrupted".
    """
    from bench.store.rundir import claim, mark_failed
    from bench.sigguard import GUARD

    if opts.bus is not None and opts.results_only:
        raise InputError(f"results_only is for in-process runs; this run is on {opts.bus.describe()}, recorded")
    if opts.bus is None and opts.transport not in TRANSPORTS:
        raise InputError(f"transport must be one of {', '.join(map(repr, TRANSPORTS))}, got {opts.transport!r}")
    contract = dbc.load(scenario.imu.layout)
    with GUARD.deferred():
        rd = claim(Path(opts.out_dir), force=opts.force)
        try:
            if opts.bus is None:
                result = _run_in_process(scenario, contract, rd.path, opts)
            else:
                result = run_across_processes(scenario, contract, rd.path, opts)
            rd.commit()
            return result
        except RunInterrupted:
            rd.commit()  # the manifest is final ("interrupted"): this run replaced the previous one
            raise
        except BaseException as err:
            # failed before its first frame (a bad fault table, a bus that does not open): nothing is
            # left that a later run would have to --force away; later: the manifest says "failed"
            if not (isinstance(err, BenchError) and rd.discard_if_nothing_recorded(opts.log_name)):
                mark_failed(rd.path / "manifest.json", err)
            raise
        finally:
            rd.release()


def _default_shim(cfg, contract, bus):
    import dut_shim

    return dut_shim.Shim(cfg, contract, tx_bus=bus)


def _run_in_process(scenario, contract, out: Path, opts: RunOptions) -> RunResult:
    """Lock-step on the IMU time base (bench.run.lockstep): the emulator's frames (faults applied)
    -> the DUT shim, which sends its INS frames on the same bus; the recorder and the monitor
    observe every frame. The bus: ``opts.transport`` "memory" (bench.run.memory: python-can's
    virtual bus bit for bit without the bus, the frames encoded a chunk at a time, the monitor and
    the recorder a block at a time) or "virtual" (python-can's virtual bus, frame by frame)."""
    import emulator

    rate = float(scenario.imu.rate_hz)
    n_total = end_samples(scenario, opts)
    imu_cfg = wiring.imu_config(scenario)
    shim_cfg = wiring.shim_config(scenario)
    gen = emulator.ImuGenerator(imu_cfg, np.random.default_rng(scenario.run.seed))
    manifest = Manifest(out / "manifest.json", manifest_content(scenario, contract, opts, "in-process"))
    faults = wiring.faults(scenario, contract, manifest)  # a bad [[faults]] table fails before any bus exists
    channel = unique_virtual_channel()
    memory = opts.transport == "memory"
    if memory:  # bench.run.memory: the virtual bus's frames, bit for bit, without the bus
        imu_bus = None
        transport = MemoryTransport(channel)
        dut_bus = transport.bus
    else:
        imu_bus = can.Bus(interface="virtual", channel=channel, preserve_timestamps=True)
        dut_bus = can.Bus(interface="virtual", channel=channel, preserve_timestamps=True, receive_own_messages=True)
    tx = emulator.Transmitter(imu_bus, contract, imu_cfg, faults=faults, batch=memory)
    if memory:
        transport._sent = tx.count_sent
    else:
        transport = VirtualBusTransport(tx.send, dut_bus, purge=(imu_bus,))
    make_shim: ShimFactory = opts.shim_factory or _default_shim
    shim = make_shim(shim_cfg, contract, dut_bus) if opts.dut == "shim" else None
    truth = _TruthRing()
    timeline = Timeline()
    if memory:  # a block of frames at a time: the same checks, the IMU frames column-wise
        monitor = BlockMonitor(contract, rate, truth.at, on_row=timeline.add)
    else:
        monitor = Monitor(contract, rate, truth.at, on_row=timeline.add)
    if opts.results_only:
        recorder = NullRecorder()
    else:
        recorder = Recorder(out / opts.log_name, channel_aliases={channel: IN_PROCESS_CHANNEL})
    truth_writer = TruthWriter(out / "truth.csv")
    progress = Progress(opts.progress, n_total, scenario.name)
    observers = (recorder.batched() if memory else recorder, monitor, progress)

    def on_chunk(chunk) -> None:
        truth.add(chunk)
        truth_writer.write_chunk(chunk)

    t_wall0 = time.perf_counter()
    interrupted = None
    try:
        with StopSignals() as stop:
            stats = run_lockstep(emulator_steps(gen, tx, n_total, chunk_samples=CHUNK_SAMPLES, on_chunk=on_chunk),
                                 transport, shim, observers, stop=stop.check)
            if stop.stopped:
                interrupted = stop.signal_name
    finally:
        progress.close()
        recorder.close()
        truth_writer.close()
        if imu_bus is not None:
            imu_bus.shutdown()
        dut_bus.shutdown()
    wall_s = time.perf_counter() - t_wall0
    monitor.flush()
    dut_counts = wiring.shim_counters(shim) if shim is not None else None
    extra = {"wall_s": wall_s, "realtime_factor": (n_total / rate) / wall_s if wall_s > 0 else math.inf,
             "imu_sent": stats.source_frames, "tx": wiring.tx_stats(tx), "faults_list": faults,
             "imu_samples_expected": n_total, "t_expected_s": n_total / rate,
             "rx_dropped_frames": None,  # lock-step: nothing to be late, no queue
             **run_facts.not_measured()}
    if opts.results_only:
        extra["recording"] = False  # results only: no frames log, no plot (the monitor saw every frame)
    return finalise(scenario, contract, out, opts, manifest, monitor, timeline, recorder, dut_counts, extra, interrupted)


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
