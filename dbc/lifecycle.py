"""A program's life under SIGINT and SIGTERM: one line and exit status 130 / 143, never a traceback.

:class:`Signals` takes the two signals over for the program's whole life (raise at once, or, in a
deferred section, only set a flag); :func:`run_program` is ``main()`` of each of the three
programs: the handlers first, then the body, its known errors as one line and exit 2. Standard
library only, so a program installs its handlers before python-can, cantools and numpy load.
:mod:`dbc.program` re-exports every name.
"""

from __future__ import annotations

import contextlib
import signal
import threading
from typing import Callable

import sys

EXIT_STATUS = {"SIGINT": 130, "SIGTERM": 143}


class UsageError(Exception):
    """A problem the user can fix (a flag, a file, a bus): one line, exit status 2."""


def one_line(err: BaseException) -> str:
    """An error as one line: an OSError's file and reason, else its first line; never a traceback."""
    if isinstance(err, OSError):
        return f"{err.filename}: {err.strerror or err}" if err.filename else f"{err.strerror or err}"
    return str(err).splitlines()[0] if str(err) else type(err).__name__


def say(line: str) -> None:
    """One line on stderr; a closed stderr is not a second error."""
    with contextlib.suppress(OSError, ValueError):
        print(line, file=sys.stderr, flush=True)


__all__ = ["EXIT_STATUS", "Interrupted", "Signals", "UsageError", "interrupt_in", "one_line", "run_program", "say"]


class Interrupted(KeyboardInterrupt):
    """SIGINT or SIGTERM outside a deferred section: the program stops (exit status 130 / 143).

    A KeyboardInterrupt, so that no ``except Exception`` swallows it and code that already stops
    cleanly on Ctrl-C does the same on SIGTERM.
    """

    def __init__(self, signal_name: str):
        super().__init__(signal_name)
        self.signal_name = signal_name
        self.exit_status = EXIT_STATUS.get(signal_name, 130)


class Signals:
    """SIGINT and SIGTERM for a program's whole life: raise at once, or (deferred) only set a flag."""

    SIGNALS = (signal.SIGINT, signal.SIGTERM)

    def __init__(self):
        self.caught: str | None = None  # the first signal seen
        self.stop = threading.Event()  # set by every signal: a run loop's stop event
        self.installed = False
        self._deferring = 0
        self._old: dict = {}

    def install(self) -> "Signals":
        """Take over SIGINT and SIGTERM (main thread only; elsewhere a no-op). Clears :attr:`caught`.

        A signal that lands while the handlers go in (the moment they are visible to a sender) is
        held and raised as :class:`Interrupted` at the end of this call, never in between: the
        caller calls this inside its ``try``."""
        self.caught = None
        self.stop = threading.Event()
        self._deferring = 1  # until every handler is in: a signal only sets the flag
        try:
            if not self.installed:
                try:
                    for s in self.SIGNALS:
                        self._old[s] = signal.signal(s, self._handle)
                    self.installed = True
                except ValueError:  # not the main thread: whoever runs us handles signals
                    pass
        finally:
            self._deferring = 0
        self.check()
        return self

    def uninstall(self) -> None:
        """Give the previous handlers back (a program run in-process, e.g. from a test, leaves none behind)."""
        if self.installed:
            for s, h in self._old.items():
                signal.signal(s, h)
            self._old.clear()
            self.installed = False
        self._deferring = 0

    def exit_with(self, status: int) -> None:
        """The program is done and its exit status decided: a signal during the interpreter's
        teardown is ignored rather than turned into -15 or a traceback.

        Ignored, not handled: the interpreter resets Python-level handlers to the default late in
        its shutdown, but leaves an ignored signal ignored. SIGKILL still stops a stuck teardown.
        """
        with contextlib.suppress(ValueError):
            for s in self.SIGNALS:
                signal.signal(s, signal.SIG_IGN)
        self.installed = False
        self._old.clear()

    def _handle(self, signum, _frame) -> None:
        name = signal.Signals(signum).name
        if self.caught is None:
            self.caught = name
        self.stop.set()
        if self._deferring == 0:
            raise Interrupted(name)

    @property
    def exit_status(self) -> int:
        """130 / 143 for the first signal caught, 0 if none."""
        return EXIT_STATUS.get(self.caught, 130) if self.caught else 0

    @contextlib.contextmanager
    def deferred(self):
        """Inside: a signal only sets :attr:`caught` and :attr:`stop`; the code checks them at its safe points."""
        self._deferring += 1
        try:
            yield self
        finally:
            self._deferring -= 1

    def check(self) -> None:
        """Raise :class:`Interrupted` for a signal caught while deferred (outside a deferred section)."""
        if self.caught is not None and self._deferring == 0:
            raise Interrupted(self.caught)


def _settle(signals: Signals, argv: list[str] | None, status: int) -> None:
    """The status is decided: ignore further signals (the program) or give the caller's handlers
    back (in-process); a signal landing while that happens is not a second error."""
    while True:
        try:
            if argv is None:
                signals.exit_with(status)
            else:
                signals.uninstall()
            return
        except Interrupted:
            continue


def interrupt_in(err: BaseException) -> Interrupted | None:
    """The :class:`Interrupted` an exception was raised from (its ``__cause__`` chain), or None."""
    seen = set()
    while err is not None and id(err) not in seen:
        if isinstance(err, Interrupted):
            return err
        seen.add(id(err))
        err = err.__cause__
    return None


def run_program(prog: str, body: Callable[[Signals], int], *, argv: list[str] | None,
                signals: Signals | None = None, on_interrupt: Callable[[Interrupted], str] | None = None) -> int:
    """``main()`` of a program: :class:`Signals` first, then ``body(signals)`` -> exit status.

    A :class:`UsageError` or ``dbc.DbcError`` (known errors) and an unforeseen OSError become one
    line ``PROG: ...`` and exit status 2 (or the error's ``exit_status``); an interrupt becomes
    ``PROG: interrupted by SIGNAL`` (plus what ``on_interrupt`` returns) and 130 / 143. Run as the
    program itself (``argv`` None) a signal after the status is decided is ignored; called
    in-process the caller's handlers come back.
    """
    from dbc.errors import DbcError

    if argv is None:  # the program itself: python-can's MF4 engine only where MF4 is met (dbc.engines)
        from dbc.engines import defer_mf4_engine

        defer_mf4_engine(sys.argv[1:])
    signals = signals or Signals()
    status = 130
    try:
        try:
            signals.install()  # inside the try: a signal the moment the handlers are in is ours
            status = int(body(signals) or 0)
        except (UsageError, DbcError) as err:
            status = int(getattr(err, "exit_status", 2))
            say(f"{prog}: {err}")
        except OSError as err:  # a file-system error not foreseen: one line, never a traceback
            status = 2
            say(f"{prog}: {one_line(err)}")
        except Interrupted as sig:
            status = sig.exit_status
            say(f"{prog}: interrupted by {sig.signal_name}{on_interrupt(sig) if on_interrupt else ''}")
        except RuntimeError as err:
            # Python < 3.12 wraps an exception raised in __set_name__ in a RuntimeError: a signal
            # that lands while an imported module creates a class (a dataclass's fields) is still ours
            sig = interrupt_in(err)
            if sig is None:
                raise
            status = sig.exit_status
            say(f"{prog}: interrupted by {sig.signal_name}{on_interrupt(sig) if on_interrupt else ''}")
    except Interrupted as sig:  # a second signal while the first one's line was written
        status = sig.exit_status
    finally:
        _settle(signals, argv, status)
    return status
