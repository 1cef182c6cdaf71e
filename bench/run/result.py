"""The typed result of a run (:class:`RunResult`); ``to_json()`` is result.json, key for key.

``bench.run.runner.run`` returns one; result.json is written from ``to_json()``, whose keys,
values and order are the file's contract (docs/operator.md). ``from_json`` reads one back.
Angles are in rad; ``frames`` and ``run`` keep result.json's own counters and run facts (their
keys depend on the mode: in process or across processes).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Mapping

__all__ = ["Artifacts", "Attitude", "AttitudeError", "Judgement", "RunResult", "StateChange"]

_AXES = ("roll_rad", "pitch_rad", "heading_rad")


@dataclass(frozen=True)
class Attitude:
    """Roll, pitch and heading (rad): a truth, an estimate, a predicted error or a tolerance."""

    roll_rad: float
    pitch_rad: float
    heading_rad: float

    def to_json(self) -> dict[str, float]:
        return {"roll_rad": self.roll_rad, "pitch_rad": self.pitch_rad, "heading_rad": self.heading_rad}

    @classmethod
    def from_json(cls, d: Mapping[str, float] | None) -> "Attitude | None":
        return None if d is None else cls(*(d[a] for a in _AXES))


@dataclass(frozen=True)
class AttitudeError(Attitude):
    """Estimate minus truth (rad; heading wrapped), and the instantaneous heading's error."""

    heading_inst_rad: float = float("nan")

    def to_json(self) -> dict[str, float]:
        return {**super().to_json(), "heading_inst_rad": self.heading_inst_rad}

    @classmethod
    def from_json(cls, d: Mapping[str, float] | None) -> "AttitudeError | None":
        return None if d is None else cls(*(d[a] for a in _AXES), heading_inst_rad=d["heading_inst_rad"])


@dataclass(frozen=True)
class Artifacts:
    """Where the run's files are (paths as strings, as in result.json); ``truth`` None if absent."""

    log: str | None  # None: not recorded (a results-only run)
    timeline: str
    plot: str | None  # None: a results-only run
    manifest: str
    truth: str | None

    def to_json(self) -> dict[str, str | None]:
        return {"log": self.log, "timeline": self.timeline, "plot": self.plot, "manifest": self.manifest,
                "truth": self.truth}


@dataclass(frozen=True)
class StateChange:
    """The DUT's alignment state changed to ``state`` at IMU time ``t_s``."""

    t_s: float
    state: str


@dataclass(frozen=True)
class Judgement:
    """What the oracle's verdict adds to a judged run (absent from an interrupted one)."""

    false_alarm_rate: float | None
    thresholds: Mapping[str, Any]
    sensitivity: Mapping[str, Any]


@dataclass(frozen=True)
class RunResult:
    """One run's outcome. ``verdict`` is "pass", "fail", "inconclusive" or "interrupted"."""

    scenario: str
    verdict: str
    t_end_s: float
    alignment_state: str
    truth: Attitude | None
    estimate: Attitude | None
    error: AttitudeError | None
    predicted: Attitude | None
    tolerance: Attitude | None
    frames: Mapping[str, Any]
    artifacts: Artifacts
    reasons: tuple[str, ...]
    run: Mapping[str, Any]
    dut_counters: Mapping[str, int] | None
    states: tuple[StateChange, ...]
    judgement: Judgement | None = None

    @property
    def passed(self) -> bool:
        return self.verdict == "pass"

    def to_json(self) -> dict[str, Any]:
        """result.json's content: the same keys, values and order as ever."""
        d: dict[str, Any] = {
            "scenario": self.scenario,
            "verdict": self.verdict,
            "t_end_s": self.t_end_s,
            "alignment_state": self.alignment_state,
            "truth": _json(self.truth), "estimate": _json(self.estimate), "error": _json(self.error),
            "predicted": _json(self.predicted), "tolerance": _json(self.tolerance),
            "frames": dict(self.frames),
            "artifacts": self.artifacts.to_json(),
            "reasons": list(self.reasons),
            "run": dict(self.run),
            "dut_counters": None if self.dut_counters is None else dict(self.dut_counters),
            "states": [{"t_s": s.t_s, "state": s.state} for s in self.states],
        }
        if self.judgement is not None:
            j = self.judgement
            d["false_alarm_rate"] = j.false_alarm_rate
            d["thresholds"] = j.thresholds
            d["sensitivity"] = j.sensitivity
        return d

    @classmethod
    def from_json(cls, d: Mapping[str, Any]) -> "RunResult":
        """A result.json's content, typed (the inverse of :meth:`to_json`)."""
        judged = "false_alarm_rate" in d
        return cls(
            scenario=d["scenario"], verdict=d["verdict"], t_end_s=d["t_end_s"], alignment_state=d["alignment_state"],
            truth=Attitude.from_json(d["truth"]), estimate=Attitude.from_json(d["estimate"]),
            error=AttitudeError.from_json(d["error"]), predicted=Attitude.from_json(d["predicted"]),
            tolerance=Attitude.from_json(d["tolerance"]), frames=dict(d["frames"]),
            artifacts=Artifacts(**d["artifacts"]), reasons=tuple(d["reasons"]), run=dict(d["run"]),
            dut_counters=None if d["dut_counters"] is None else dict(d["dut_counters"]),
            states=tuple(StateChange(s["t_s"], s["state"]) for s in d["states"]),
            judgement=Judgement(d["false_alarm_rate"], d["thresholds"], d["sensitivity"]) if judged else None)


def _json(a: Attitude | None) -> dict[str, float] | None:
    return None if a is None else a.to_json()
