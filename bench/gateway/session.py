"""One gateway session, as ``imu-bench gateway`` runs it: check everything, open, forward, record, report.

Order, so that bad input is one line before any frame is forwarded: the contract (``--layout`` /
``--dbc``, or the scenario's layout), the fault plan and its triggers, the two buses' settings
(the same channel on both sides refused), the ready file, the record directory (claimed), the two
buses (opened), the faults bound. Then the ready file is written, the threads forward until
``duration_s`` or SIGINT / SIGTERM, and the record and the summary are written whatever ended it.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from dataclasses import dataclass
from pathlib import Path

__all__ = ["GatewayOptions", "run_gateway", "summary_lines"]


@dataclass(frozen=True)
class GatewayOptions:
    """What ``imu-bench gateway`` was asked (the two sides as python-can flag namespaces)."""

    imu_side: argparse.Namespace
    ins_side: argparse.Namespace
    layout: str | None = None
    dbc: Path | None = None
    faults: Path | None = None
    scenario: str | None = None
    rate_hz: float | None = None
    record: Path | None = None
    duration_s: float | None = None
    ready_file: Path | None = None
    summary: Path | None = None
    kernel: bool = False
    realtime: bool = False  # SCHED_FIFO for the forwarding threads where permitted (dbc.program.enter_realtime)
    cpu: int | None = None  # with realtime: pinned to this CPU


def _contract(opts: GatewayOptions, scenario):
    import dbc
    from bench.errors import InputError

    if opts.dbc is not None:
        return dbc.load_file(opts.dbc)
    fd = bool(getattr(opts.imu_side, "fd", False) or getattr(opts.ins_side, "fd", False))
    if scenario is not None:
        layout = scenario.imu.layout
        if opts.layout is not None and opts.layout != layout:
            raise InputError(f"--layout {opts.layout}: the scenario {scenario.name} is {layout}; leave --layout out")
        return dbc.load(layout)
    return dbc.load(opts.layout or ("fd" if fd else "classic"))


def _plan(opts: GatewayOptions, contract, scenario):
    from bench.errors import InputError
    from bench.faults.base import Param
    from bench.gateway.plan import GatewayPlan, default_rate_hz, load_plan, plan_from_scenario

    if opts.rate_hz is not None:
        Param("float", None, 0.0, 100000.0, lo_open=True).check("rate_hz", opts.rate_hz)
    if scenario is not None:
        plan = plan_from_scenario(scenario, contract)
        if opts.rate_hz is not None and opts.rate_hz != plan.rate_hz:
            raise InputError(f"--rate {opts.rate_hz:g}: the scenario {scenario.name} runs at {plan.rate_hz:g} Hz; "
                             "leave --rate out")
        return plan
    if opts.faults is not None:
        return load_plan(opts.faults, contract, rate_hz=opts.rate_hz)
    return GatewayPlan([], [], float(opts.rate_hz or default_rate_hz(contract)), 0, "no faults")


def _specs(opts: GatewayOptions, contract):
    from bench.errors import InputError
    from bench.run.buses import BusSpec

    imu = BusSpec.from_args(opts.imu_side, fd=contract.is_fd).resolved()
    ins = BusSpec.from_args(opts.ins_side, fd=contract.is_fd).resolved()
    if (imu.interface, str(imu.channel)) == (ins.interface, str(ins.channel)):
        raise InputError(f"--to {ins.channel}: the same channel as --from ({imu.describe()}); the gateway sits "
                         "between two buses, give the INS computer's channel")
    return imu, ins


def summary_lines(summary: dict) -> list[str]:
    """The summary as the few lines ``imu-bench gateway`` prints at the end."""
    a, b = summary["imu_to_ins"], summary["ins_to_imu"]
    lat = a["latency_in_gateway"]
    lines = [f"gateway: IMU -> INS received {a['received']}, sent {a['sent']}; INS -> IMU received {b['received']}, "
             f"sent {b['sent']}; bus errors {summary['bus_errors']}"
             + (f" (last: {a['last_error'] or b['last_error']})" if summary["bus_errors"] else "")]
    if lat["frames_timed"]:
        lines.append(f"gateway: time inside the gateway, IMU -> INS (every 8th frame): p50 {lat['p50_us']:.0f} us, p99 {lat['p99_us']:.0f} us, "
                     f"max {lat['max_us']:.0f} us")
    drops = summary.get("kernel_rx_drops") or {}
    if any(v for v in drops.values()):
        lines.append("gateway: frames the kernel dropped before the gateway read them: "
                     + ", ".join(f"{side} {n}" for side, n in drops.items() if n is not None))
    for f in summary.get("faults", []):
        trig = f.get("trigger")
        when = "" if trig is None else (f", trigger {'fired at ' + format(trig['fired_t_s'], 'g') + ' s' if trig['fired'] else 'never fired'}")
        lines.append(f"gateway: fault {f['index']} {f['kind']} on {f['target']}: {f['frames_touched']} frame(s) touched{when}")
    return lines


def _kernel(opts: GatewayOptions, plan, contract, imu, ins) -> int:
    from bench.gateway.kernel import kernel_rules

    for line in kernel_rules(plan, contract, imu, ins):
        print(line)
    return 0


def _open(spec):
    """The gateway's own raw socket for a plain SocketCAN channel (bench.gateway.rawcan: one syscall a
    frame each way, the kernel's drop count); python-can's bus for anything else."""
    from bench.errors import BusError
    from bench.run.buses import open_bus

    if spec.interface != "socketcan" or spec.channel is None or spec.extra or spec.timing is not None \
            or spec.bitrate or spec.data_bitrate:
        return open_bus(spec)
    from bench.gateway.rawcan import GatewaySocket
    from dbc import program

    try:
        return GatewaySocket(str(spec.channel), fd=spec.fd)
    except OSError as err:
        raise BusError(f"cannot open CAN bus, interface 'socketcan' channel {spec.channel!r}: "
                       f"{program.reason(err)}") from err


def run_gateway(opts: GatewayOptions, *, stop_event=None, on_ready=None) -> int:
    """The whole session; returns the exit status (0, or 130 / 143 when a signal ended it).

    ``stop_event`` (a ``threading.Event``): set it to end the session as a signal would, for a
    caller that runs the gateway in a thread (tests over python-can's virtual bus); ``on_ready(gateway)``
    is called where the ready file is written."""
    from bench.errors import InputError
    from bench.gateway.forward import Gateway
    from bench.gateway.live import LiveFaults
    from bench.gateway.record import GatewayRecord
    from bench.run.buses import rx_dropped_frames
    from bench.run.recorder import StopSignals
    from bench.sigguard import EXIT_STATUS
    from bench.store.rundir import atomic_write_text, check_output_file

    scenario = None
    if opts.scenario is not None:
        from bench.scenario import load_scenario

        scenario = load_scenario(opts.scenario)
    contract = _contract(opts, scenario)
    plan = _plan(opts, contract, scenario)
    imu_spec, ins_spec = _specs(opts, contract)
    if opts.kernel:
        return _kernel(opts, plan, contract, imu_spec, ins_spec)
    for path, flag in ((opts.ready_file, "--ready-file"), (opts.summary, "--summary")):
        if path is not None:
            check_output_file(path, flag)
    if opts.ready_file is not None:
        opts.ready_file.unlink(missing_ok=True)  # never a stale one from an earlier session
    content = {"buses": {"imu_side": imu_spec.describe(), "ins_side": ins_spec.describe()},
               "layout": contract.layout, "dbc": str(contract.path), "plan": plan.describe()}
    with StopSignals() as stop:
        record = None
        buses = []
        try:
            if opts.record is not None:
                record = GatewayRecord(opts.record, imu_channel=str(imu_spec.channel), ins_channel=str(ins_spec.channel),
                                       content=content)
            buses.append(_open(imu_spec))
            buses.append(_open(ins_spec))
            live = LiveFaults(plan.faults, contract, plan.rate_hz, plan.triggers) if plan.faults else None
        except BaseException as err:
            for b in buses:
                b.shutdown()
            if record is not None:
                record.abandon(err)
            raise
        gw = Gateway(buses[0], buses[1], live=live, recorder=record)
        status = "complete"
        failed: BaseException | None = None
        realtime = None
        try:
            if opts.realtime:  # before the threads start: they inherit the policy (a bench's forwarding unit)
                from dbc import program

                realtime = program.enter_realtime(opts.cpu)
                print(f"imu-bench: gateway {realtime.message}", file=sys.stderr)
            gw.start()
            if opts.ready_file is not None:
                try:
                    atomic_write_text(opts.ready_file, f"{__import__('os').getpid()}\n")
                except OSError as err:
                    raise InputError(f"--ready-file {opts.ready_file}: cannot write: {err.strerror or err}") from err
            t_end = None if opts.duration_s is None else time.monotonic() + opts.duration_s
            if on_ready is not None:
                on_ready(gw)
            while not stop.stopped and not gw.stop_event.is_set() and not (stop_event is not None and stop_event.is_set()):
                left = None if t_end is None else t_end - time.monotonic()
                if left is not None and left <= 0:
                    break
                gw.stop_event.wait(0.05 if left is None else min(0.05, left))
        except Exception as err:  # the ready file could not be written, ...: the record says so
            failed = err
            raise
        finally:
            gw.stop()
            if realtime is not None:  # the record and the summary at the policy the process had
                realtime.restore()
            drops = {side: rx_dropped_frames(b) for side, b in zip(("imu_side", "ins_side"), buses)}
            for b in buses:
                try:
                    b.shutdown()
                except Exception:  # noqa: BLE001 - a bus that fails to close is not a second error
                    pass
            if stop.stopped:
                status = "interrupted"
            if failed is not None or gw.crashed:
                status = "failed"
            summary = gw.summary()
            summary["kernel_rx_drops"] = drops  # frames the kernel dropped before the gateway read them (None: cannot tell)
            summary["faults"] = [] if live is None else live.records()
            summary["status"] = status
            if record is not None:
                record.finish(status, summary={k: v for k, v in summary.items() if k != "faults"},
                              faults=summary["faults"])
        if opts.summary is not None:
            atomic_write_text(opts.summary, json.dumps(summary, indent=2, default=str) + "\n")
        for line in summary_lines(summary):
            print(line)
        if record is not None:
            print(f"gateway: recorded both sides in {opts.record} ({', '.join(f'{n} {c}' for n, c in record.frames().items())} "
                  "frames; manifest.json)")
        if gw.crashed:
            print(f"imu-bench: gateway stopped: {gw.crashed[0]}", file=sys.stderr)
            return 1
        if stop.stopped:
            sys.stdout.flush()
            print(f"imu-bench: gateway stopped by {stop.signal_name}; the record is complete", file=sys.stderr)
            return EXIT_STATUS.get(stop.signal_name, 130)
    return 0
