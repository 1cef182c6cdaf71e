"""pytest plugin for hardware-in-the-loop tests over real SocketCAN (registered as ``imu_can_bench``).

Installed with the package through the ``pytest11`` entry point, so a user's own test suite
gets, without any import:

- the marker ``socketcan``: the test needs a kernel SocketCAN stack. A marked test uses the
  session below automatically, so it skips (or fails in CI) with the reason when none can be had;
- ``socketcan_session`` (session scope): a :class:`bench.socketcan.session.SocketCANSession` with
  ``vcan0`` and ``vcan1`` up, natively or inside one user-mode Linux guest booted for the whole
  test session, its state in a directory of the session's ``tmp_path_factory``;
  ``session.run(argv, timeout_s=...)`` / ``session.spawn(argv)`` run programs where those
  channels exist. With a real interface configured (below) it is a host session;
- ``socketcan_channel``: the :class:`CanChannel` the bench should use: ``vcan0`` from the
  provider, or the real interface named by ``--can-interface``/``IMU_BENCH_CAN_INTERFACE``
  (``config`` takes python-can's own configuration: ``~/.canrc``, ``can.ini``, ``CAN_*``);
- ``run_scenario``: runs ``imu-bench run SCENARIO -i IF -c CH --speed S --out DIR --json FILE``
  where the channel lives and returns a :class:`ScenarioRun` with the parsed ``result.json``;
- ``assert_ins``: decodes the INS frames of a run's recording with the wire contract and
  asserts the final alignment state and attitude against the truth within tolerances.

Outside CI a missing SocketCAN stack skips with the reason; with ``CI=true`` it fails, unless
``IMU_BENCH_ALLOW_NO_SOCKETCAN=1`` opts out. The provider never runs apt-get unless asked:
``IMU_BENCH_INSTALL=1`` or ``--socketcan-install`` (``make test`` and ``.ci/run`` ask). Nothing
heavy is imported until a fixture is used.
"""

from __future__ import annotations

import dataclasses
import math
import os
from pathlib import Path
from typing import Callable, Mapping, Sequence

import pytest

# The SocketCAN tier's options, marker and fixtures live in bench/socketcan/fixtures.py; importing
# them here registers them with this plugin (pytest collects hooks and fixtures from its namespace).
from bench.socketcan.fixtures import (  # noqa: F401 - registered by name
    ENV_ALLOW_NONE, ENV_BITRATE, ENV_CHANNEL, ENV_CI, ENV_INSTALL, ENV_INTERFACE, ENV_PROVIDER, MARKER,
    PROVIDER_CHANNELS, CanChannel, ScenarioRun, _imu_bench_socketcan_marker, pytest_addoption, pytest_configure,
    real_channel_from_config, run_scenario, socketcan_channel, socketcan_session)


# ----------------------------------------------------------------------------- INS assertions
@dataclasses.dataclass(frozen=True)
class InsFinal:
    """The last complete INS output of a recording, decoded with the wire contract."""

    layout: str
    sample_counter: int
    align_state: int
    align_state_name: str
    roll_rad: float
    pitch_rad: float
    heading_rad: float
    ins_state_frames: int
    ins_attitude_records: int


ALIGN_STATE_NAMES = {0: "wait", 1: "coarse", 2: "fine", 3: "aligned", 4: "fault"}
CONVERGED = ("fine", "aligned")  # the fine loop has taken over: the attitude is the loop's estimate


def wrap_pi(angle_rad: float) -> float:
    """An angle wrapped to (-pi, pi]."""
    a = math.fmod(angle_rad, 2.0 * math.pi)
    if a > math.pi:
        a -= 2.0 * math.pi
    elif a <= -math.pi:
        a += 2.0 * math.pi
    return a


def _ins_outputs(log_path: str | os.PathLike):
    """(layout, events, frame count): events are ("state", SampleCounter, AlignState) and
    ("attitude", SampleCounter, signals) in the log's order, attitude only once complete
    (dbc.RecordAssembler: frames with a good CRC, one record per SampleCounter)."""
    import can

    import dbc

    frames = list(can.LogReader(os.fspath(log_path)))
    layout = "fd" if any(f.is_fd for f in frames) else "classic"
    events = []
    for rec in dbc.RecordAssembler(dbc.load(layout), ("ins_state", "ins_attitude")).feed_all(frames):
        if rec.stream == "ins_state":
            events.append(("state", rec.sample_counter, int(rec.signals["AlignState"])))
        else:
            events.append(("attitude", rec.sample_counter, rec.signals))
    return layout, events, len(frames)


def decode_ins_log(log_path: str | os.PathLike, *, held_repeats: bool = True) -> InsFinal:
    """The final INS state and attitude in a recorded log (any python-can log format).

    The layout follows the frames: any CAN FD frame means the FD contract. An attitude counts
    only when all messages of the ``ins_attitude`` stream arrived with a good CRC for the same
    ``SampleCounter`` (the classic layout spreads roll, pitch and heading over three frames).
    ``held_repeats=False``: the output computed from the log's last IMU sample (its first state and
    attitude), not a held output the DUT re-sent under the same SampleCounter after its input
    stopped (a timeout FAULT once the IMU is gone is not the run's: bench.run.processes ends a run
    at that output); by default the log's last word.
    """
    layout, events, n_frames = _ins_outputs(log_path)
    attitudes = [e for e in events if e[0] == "attitude"]
    states = [e for e in events if e[0] == "state"]
    if not attitudes or not states:
        raise AssertionError(f"{log_path}: no complete INS attitude record ({len(attitudes)}) or no INS_STATE "
                             f"frame ({len(states)}) in {n_frames} frames")
    _, sc, sig = attitudes[-1]
    state = states[-1][2]
    if not held_repeats:  # the last sample's events: after the last event of another SampleCounter
        i = max((j for j, e in enumerate(events) if e[1] != sc), default=-1)
        group = events[i + 1:]
        _, sc, sig = next(e for e in group if e[0] == "attitude")
        state = next((e[2] for e in group if e[0] == "state"),
                     next((e[2] for e in reversed(events[:i + 1]) if e[0] == "state"), state))
    return InsFinal(layout=layout, sample_counter=sc, align_state=state,
                    align_state_name=ALIGN_STATE_NAMES.get(state, f"state{state}"),
                    roll_rad=float(sig["Roll"]), pitch_rad=float(sig["Pitch"]), heading_rad=float(sig["Heading"]),
                    ins_state_frames=len(states), ins_attitude_records=len(attitudes))


@dataclasses.dataclass(frozen=True)
class InsRecord:
    """The INS output computed from one IMU sample: its first INS_STATE and first complete attitude."""

    sample_counter: int
    align_state: int | None
    roll_rad: float
    pitch_rad: float
    heading_rad: float

    @property
    def align_state_name(self) -> str | None:
        return None if self.align_state is None else ALIGN_STATE_NAMES.get(self.align_state, f"state{self.align_state}")


def decode_ins_records(log_path: str | os.PathLike) -> dict[int, InsRecord]:
    """Every INS output of a log by ``SampleCounter`` (first occurrence: later repeats of a held
    output, e.g. after the IMU stopped, do not overwrite what was computed from the sample)."""
    _, events, _ = _ins_outputs(log_path)
    first_state: dict[int, int] = {}
    for kind, sc, value in events:
        if kind == "state":
            first_state.setdefault(sc, value)
    out: dict[int, InsRecord] = {}
    for kind, sc, sig in events:
        if kind == "attitude" and sc not in out:
            out[sc] = InsRecord(sc, first_state.get(sc), float(sig["Roll"]), float(sig["Pitch"]),
                                float(sig["Heading"]))
    return out


def skip_if_inconclusive(result: Mapping | ScenarioRun | None) -> None:
    """An inconclusive run is neither a pass nor a fail: skip the test with the bench's reasons
    (``pytest -rs`` lists them). Nothing happens for a pass, a fail or no result."""
    if isinstance(result, ScenarioRun):
        result = result.result
    if result and result.get("verdict") == "inconclusive":
        reasons = "; ".join(result.get("reasons") or []) or "no reason given"
        pytest.skip(f"imu-bench: inconclusive, the bench could not judge the DUT: {reasons}")


def check_ins(run: ScenarioRun | str | os.PathLike, *, result: Mapping | None = None,
              truth: Mapping[str, float] | None = None, roll_rad: float | None = None,
              pitch_rad: float | None = None, heading_rad: float | None = None,
              state: str | Sequence[str] | None = CONVERGED) -> InsFinal:
    """Assert the final INS frames of a run: the alignment state, and the attitude per axis.

    ``run`` is a :class:`ScenarioRun` or the path of any recorded log (``result`` then supplies
    ``result.json``'s content, if wanted). Per axis (the heading error wrapped to (-pi, pi]):

    - with a tolerance given (``roll_rad=5e-5``): your accuracy spec, ``|estimate - truth| <= tol``;
    - without: the oracle's check, ``|(estimate - truth) - predicted| <= tolerance`` with the
      ``predicted`` error and ``tolerance`` of ``result.json`` (the warm-up bias leaves a predicted,
      non-zero steady-state error: the paper's case ends at about -21 urad roll, +27 urad pitch).

    An inconclusive run (``result.json`` verdict ``inconclusive``: the recording is incomplete, the
    host fell behind real time, the oracle is out of its validity or the scenario cannot
    discriminate) is neither pass nor fail: the test is skipped with the bench's reasons.

    The run's final output is the one computed from its last IMU sample: a held output the DUT
    re-sends after the IMU stopped (its input-timeout FAULT, in a candump log that ran on) is not
    judged. ``truth`` defaults to ``result.json``'s. ``state`` is the final AlignState expected (a name,
    or several): by default FINE or ALIGNED (a run cut short with ``--duration`` ends in FINE);
    ``state="aligned"`` for a run to the end of its fine alignment, None to not check it.
    """
    if isinstance(run, ScenarioRun):
        result = run.result if result is None else result
        log = run.artifact("log")
    else:
        log = Path(run)
    result = result or {}
    skip_if_inconclusive(result)
    final = decode_ins_log(log, held_repeats=False)  # the run ends at its last sample's output
    allowed = (state,) if isinstance(state, str) else (tuple(state) if state is not None else None)
    if allowed is not None and final.align_state_name not in allowed:
        raise AssertionError(f"{log}: final AlignState {final.align_state_name!r} ({final.align_state}), "
                             f"expected {' or '.join(repr(a) for a in allowed)}")
    truth = dict(truth) if truth is not None else result.get("truth")
    if truth is None:
        raise AssertionError(f"{log}: no truth to compare with (pass truth= or result=, or a run with result.json)")
    given = {"roll_rad": roll_rad, "pitch_rad": pitch_rad, "heading_rad": heading_rad}
    failures = []
    for axis, tol in given.items():
        err = getattr(final, axis) - float(truth[axis])
        if tol is not None:
            off, what = err, "error"
        else:
            predicted = (result.get("predicted") or {}).get(axis)
            tol = (result.get("tolerance") or {}).get(axis)
            if predicted is None or tol is None:
                raise AssertionError(f"no tolerance for {axis}: pass {axis}=, or judge a run whose result.json has "
                                     "the oracle's predicted error and tolerance")
            off, what = err - predicted, f"error {err:+.3e} minus the predicted {predicted:+.3e}"
        if axis == "heading_rad":
            off = wrap_pi(off)
        if not abs(off) <= tol:
            failures.append(f"{axis} {what} = {off:+.3e} exceeds {tol:.3e}")
    if failures:
        raise AssertionError(f"{log}: final INS attitude (SampleCounter {final.sample_counter}): "
                             + "; ".join(failures))
    return final


@pytest.fixture
def assert_ins() -> Callable[..., InsFinal]:
    """``assert_ins(run_or_log, result=None, truth=None, roll_rad=None, pitch_rad=None, heading_rad=None,
    state=("fine", "aligned"))``: see :func:`check_ins`."""
    return check_ins
