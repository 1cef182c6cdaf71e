"""The end of a run, in either mode: timeline, plot, the oracle's verdict, result.json, manifest.

Commit order: timeline.csv and plot.png, then result.json, then the manifest last (each
atomic). A signal caught during the finalisation makes the run "interrupted", whatever the
verdict would have been; one after the manifest is written is after the decision.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from bench.report.artifacts import plot_run, write_json, write_timeline
from bench.run import facts as run_facts
from bench.run import wiring
from bench.run.options import RunInterrupted, RunOptions, end_samples, signal_caught
from bench.run.result import Artifacts, Attitude, AttitudeError, Judgement, RunResult, StateChange

__all__ = ["finalise"]

ALIGN_STATES = {0: "wait", 1: "coarse", 2: "fine", 3: "aligned", 4: "fault"}
_AXES = ("roll", "pitch", "heading")


def finalise(scenario, contract, out: Path, opts: RunOptions, manifest, monitor, timeline, recorder,
             dut_counts: dict | None, extra: dict, interrupted: str | None) -> RunResult:
    """Judge the run from the monitor's timeline and write its last artifacts; returns the result.

    ``extra`` is the mode's run facts (result.json's ``run``; its ``faults_list`` is taken out,
    the faults injected). Raises :class:`RunInterrupted` once everything is written, if the run
    was interrupted.
    """
    from bench import oracle

    fault_list = extra.pop("faults_list", None)
    cols = timeline.columns()
    t = cols["t_s"]
    pred = tol = None
    if len(t):  # evaluated once: the verdict and the validity take their rows from these
        pred = oracle.predict(scenario, t)
        tol = oracle.tolerance(scenario, t)
    write_timeline(out / "timeline.csv", cols, pred, tol)
    last = monitor.last_row
    state = monitor.last_state
    align_state = "none" if state is None else ALIGN_STATES.get(state["AlignState"], "unknown")
    mc = monitor.counts
    imu_msgs = [n for n in mc.by_message if contract.spec(n).stream.startswith("imu")]
    crc_errors = sum(mc.by_message[n].bad_crc for n in imu_msgs)
    counter_errors = sum(mc.by_message[n].counter_errors for n in imu_msgs)
    n_expected = end_samples(scenario, opts)
    frames = run_facts.frame_counters(mc, int(extra.get("imu_samples_expected") or n_expected),
                                      extra.get("imu_sent"), dut_counts, crc_errors, counter_errors, recorder.frames,
                                      extra.get("rx_dropped_frames"))
    run_info = {k: v for k, v in extra.items() if k != "tx"}
    truth = estimate = error = predicted = tolerance = None
    if last is not None:
        i = len(t) - 1
        truth = Attitude(last.truth_roll_rad, last.truth_pitch_rad, last.truth_heading_rad)
        estimate = Attitude(last.roll_rad, last.pitch_rad, last.heading_rad)
        error = AttitudeError(last.roll_err_rad, last.pitch_err_rad, last.heading_err_rad, last.heading_inst_err_rad)
        predicted = Attitude(*(float(np.broadcast_to(getattr(pred, f"{a}_err_rad"), t.shape)[i]) for a in _AXES))
        tolerance = Attitude(*(float(np.broadcast_to(getattr(tol, f"{a}_rad"), t.shape)[i]) for a in _AXES))
    verdict, reasons, judgement = "unjudged", [], None
    if interrupted:
        verdict = "interrupted"
        reasons.append(f"run interrupted by {interrupted}")
    else:
        ins_period_s = max(contract.spec(n).cycle_time_ms for n in contract.streams["ins_attitude"]) / 1000.0
        facts = oracle.RunFacts(
            expected_end_s=n_expected / float(scenario.imu.rate_hz),
            expected_samples=n_expected, samples_seen=int(mc.imu_samples_seen),
            t_end_s=float(last.t_s) if last is not None else None, rx_dropped_frames=run_info.get("rx_dropped_frames"),
            tx_late_max_s=run_info.get("tx_late_max_s"), tx_late_p99_s=run_info.get("tx_late_p99_s"),
            dut_late_max_s=run_info.get("dut_late_max_s"), dut_late_p99_s=run_info.get("dut_late_p99_s"),
            dut_late_ticks=run_info.get("dut_late_ticks"), speed=float(opts.speed) if opts.bus is not None else 1.0,
            faults_injected=bool(fault_list or scenario.faults), ins_period_s=ins_period_s,
            imu_frames_missing=frames.get("bench_imu_frames_missing"), source_error=run_info.get("emulator_error"))
        v = oracle.judge(scenario, error.to_json() if error is not None else None,
                         timeline=cols if len(t) else None, alignment_state=align_state,
                         t_final_s=float(last.t_s) if last is not None else None, facts=facts,
                         # the oracle's own validity, at the final time only (rows just after the
                         # averaging starts would be flagged as unsettled: oracle.validity)
                         model_notes=_validity(oracle, scenario, float(last.t_s), t, pred, tol) if last is not None else (),
                         at_timeline=(pred, tol) if len(t) else None)
        vd = v.to_dict()
        verdict, reasons = v.verdict, list(v.reasons)
        judgement = Judgement(v.false_alarm_rate, vd["thresholds"], vd["sensitivity"])
        if last is not None:
            tolerance = Attitude(*(v.checks[a].tolerance_rad for a in _AXES))  # the bands judged
    late = None if interrupted else signal_caught()
    if late:  # a signal during the finalisation: the run is interrupted, whatever the verdict would have been
        interrupted = late
        verdict, reasons = "interrupted", [f"run interrupted by {late} during finalisation"]

    def result_of(verdict, reasons) -> RunResult:
        return RunResult(
            scenario=scenario.name, verdict=verdict, t_end_s=float(last.t_s) if last else 0.0,
            alignment_state=align_state, truth=truth, estimate=estimate, error=error, predicted=predicted,
            tolerance=tolerance, frames=frames, artifacts=_artifacts(out, opts), reasons=tuple(reasons), run=run_info,
            dut_counters=dut_counts, states=tuple(StateChange(ts, s) for ts, s in monitor.states_seen),
            judgement=judgement)

    result = result_of(verdict, reasons)
    if opts.plot and not getattr(opts, "results_only", False) and len(t) and not (interrupted or signal_caught()):  # a signal: no slow plot, finish now
        # written only if no signal came while it was drawn: its title states the verdict
        plot_run(out / "plot.png", cols, pred, tol, title=f"{scenario.name}: alignment errors (estimate minus truth)",
                 marks=oracle.paper_marks(scenario), result=result.to_json(),  # after the verdict: in the title
                 keep=lambda: not signal_caught())
    late = None if interrupted else signal_caught()
    if late:  # a signal while the plot was drawn (or skipped): interrupted, as above
        interrupted = late
        verdict, reasons = "interrupted", [f"run interrupted by {late} during finalisation"]
        result = result_of(verdict, reasons)
    # commit order: result.json, then the manifest last (both atomic). A signal from here on is
    # after the decision: the files agree ("complete") and the command exits with the verdict.
    write_json(out / "result.json", result.to_json())
    manifest.finish("interrupted" if interrupted else "complete", frames_recorded=recorder.frames,
                    interrupted_by=interrupted, verdict=verdict, faults=wiring.fault_records(fault_list))
    if interrupted:
        raise RunInterrupted(interrupted, out)
    return result


def _validity(oracle, scenario, t_last: float, t, pred, tol) -> tuple[str, ...]:
    """``oracle.validity(scenario, [t_last])``, from the timeline's last row where that is t_last."""
    if pred is not None and len(t) and float(t[-1]) == t_last:
        from bench.oracle.prediction import take_rows

        last = slice(-1, None)
        return oracle.validity(scenario, [t_last], pred=take_rows(pred, last), tol=take_rows(tol, last))
    return oracle.validity(scenario, [t_last])


def _artifacts(out: Path, opts: RunOptions) -> Artifacts:
    lean = getattr(opts, "results_only", False)  # results only: no log, no plot (result.json's run.recording false)
    return Artifacts(log=None if lean else str(out / opts.log_name), timeline=str(out / "timeline.csv"),
                     plot=None if lean else str(out / "plot.png"),
                     manifest=str(out / "manifest.json"),
                     truth=str(out / "truth.csv") if (out / "truth.csv").exists() else None)
