"""The calling thread's scheduling (policy and CPUs), for tests that run a program's main() with
--realtime in the test's own thread: what it was, and put back whatever main() was granted."""

from __future__ import annotations

import contextlib
import os


def scheduling() -> tuple[int, set[int]]:
    """(policy, CPUs) of the calling thread."""
    return os.sched_getscheduler(0), os.sched_getaffinity(0)


@contextlib.contextmanager
def scheduling_put_back():
    """Yields the thread's scheduling before; restores it on the way out."""
    before = scheduling()
    try:
        yield before
    finally:
        os.sched_setscheduler(0, before[0], os.sched_param(0))
        os.sched_setaffinity(0, before[1])
