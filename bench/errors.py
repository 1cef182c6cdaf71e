"""The bench's exception tree.

Every error a user can cause (a bad scenario file, a bad command-line value, a log that cannot
be read, a bus that cannot be opened) is a :class:`BenchError`. The CLI turns it into one line
on stderr and exit status 2; library code raises, it never logs and continues.

:func:`did_you_mean` is the one "did you mean" hint every error message uses.
"""

from __future__ import annotations

import re
from typing import Iterable, Mapping


class BenchError(Exception):
    """Root of the bench's errors: one line, naming the setting and the bad value.

    Library code names settings by their field names (``speed``, ``start_s``) and lists them in
    ``fields``; the command line shows the same line with each field replaced by its flag
    (:meth:`with_flags`), so only bench.cli knows the flags.
    """

    exit_status = 2

    def __init__(self, *args, fields: Iterable[str] = ()):
        super().__init__(*args)
        self.fields = tuple(fields)

    def with_flags(self, flags: Mapping[str, str]) -> str:
        """The message with the first mention of each of its fields replaced by the field's flag."""
        msg = str(self)
        for name in self.fields:
            flag = flags.get(name)
            if flag:
                msg = re.sub(rf"(?<![\w-]){re.escape(name)}(?![\w-])", lambda _m, f=flag: f, msg, count=1)
        return msg


class ScenarioError(BenchError):
    """A scenario file is missing, not TOML, or has an unknown key, a wrong type or a bad value."""


class InputError(BenchError):
    """A command-line value, a log file or a configuration file is unusable."""


class BusError(BenchError):
    """A CAN interface or channel cannot be opened or used."""


class SocketCANUnavailable(BusError):
    """No kernel SocketCAN stack can be had here (neither native vcan nor user-mode Linux)."""


def did_you_mean(word: str, choices: Iterable[str], cutoff: float = 0.6, *, quote: bool = True) -> str:
    """``"; did you mean 'x'?"`` for the closest of ``choices`` (``x`` bare with ``quote=False``),
    or ``""`` when none is close."""
    import difflib  # only on the error path

    close = difflib.get_close_matches(str(word), sorted(set(map(str, choices))), n=1, cutoff=cutoff)
    if not close:
        return ""
    return f"; did you mean {close[0]!r}?" if quote else f"; did you mean {close[0]}?"
