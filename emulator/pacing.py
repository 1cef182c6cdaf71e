"""How the paced transmitter waits for a deadline: sleep most of the way, spin the rest.

``time.sleep`` to an absolute deadline wakes late by the kernel's wake-up latency (on a shared
virtual machine 50-300 us at p99, a few ms at worst); a loop that compares ``monotonic()`` with
the deadline is exact to its own iteration (well under 1 us) but costs a core while it runs. The
transmitter does both (:func:`wait_until`): it sleeps to :data:`SPIN_MARGIN_S` before the deadline,
then spins. The margin is chosen to cover the usual wake-up latency, so the wake-up is almost always
early and the spin absorbs it; a wake-up later than the margin (a preempted process) is late by
the excess only.

The cost is the spin: at most the margin per period, so ``SPIN_MARGIN_S x rate x speed`` of one
core (300 us at 100 Hz: 3 %; at 400 Hz: 12 %; measured by ``imu-bench perf``, case 4). To keep a
fast run (``speed`` well above 1) from spinning most of each period, the spin is capped at
:data:`SPIN_MAX_FRACTION` of the period (:func:`spin_budget_s`).

Only a clock that says it can spin (``can_spin = True``: :class:`~emulator.timing.RealClock`)
spins: a simulated clock does not move while it is read, so with any other clock the wait is one
sleep to the deadline, as before.

The transmitter also builds a sample's frames *before* waiting for its deadline
(:meth:`emulator.transmitter.Transmitter.run_paced`), so after the wake-up only ``bus.send`` is left.
"""

from __future__ import annotations

from typing import Any

SPIN_MARGIN_S = 300e-6
"""Seconds before a deadline at which the sleep ends and the spin begins. Measured on the 2-core
shared virtual machine of docs/performance.md: ``time.sleep`` wakes within 300 us in about 99 %
of cases there; a smaller margin lets more wake-ups land after the deadline, a larger one burns
more of a core for little gain. 0 turns the spin off (one sleep to the deadline)."""

SPIN_MAX_FRACTION = 0.25
"""The spin never takes more than this fraction of a period (a run at high ``speed``)."""


def spin_budget_s(clock: Any, period_s: float, margin_s: float | None = None) -> float:
    """The spin before each deadline for this clock and period: ``min(margin, fraction x period)``,
    0 for a clock that cannot spin (one that does not set ``can_spin``)."""
    if not getattr(clock, "can_spin", False):
        return 0.0
    margin = SPIN_MARGIN_S if margin_s is None else float(margin_s)
    if not margin >= 0.0:
        raise ValueError(f"spin margin must be >= 0 s, got {margin_s!r}")
    return min(margin, SPIN_MAX_FRACTION * period_s)


def wait_until(clock: Any, due_s: float, spin_s: float = 0.0) -> float:
    """Wait for ``clock.monotonic()`` to reach ``due_s``; return the time read on waking.

    Sleeps to ``due_s - spin_s`` and then reads the clock in a loop until ``due_s`` (``spin_s > 0``,
    only for a clock that can spin: see :func:`spin_budget_s`); else one sleep to ``due_s``. A wait
    that starts after ``due_s`` returns at once (the caller measures how late)."""
    monotonic = clock.monotonic
    now = monotonic()
    if spin_s > 0.0:
        if due_s - now > spin_s:
            clock.sleep(due_s - now - spin_s)
            now = monotonic()
        while now < due_s:
            now = monotonic()
        return now
    if due_s > now:
        clock.sleep(due_s - now)
        now = monotonic()
    return now
