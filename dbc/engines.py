"""python-can's MF4 engine, loaded only by a program that reads or writes MF4.

``import can`` imports ``can.io.mf4``, which imports asammdf (and through it pandas and more)
whenever asammdf is installed, as it is with the ``mf4`` and ``test`` extras. That costs every
process about 0.4 s on a quiet host and about 3 s in a user-mode Linux guest (measured: ``import
can`` 4.1 s there with asammdf, 1.1 s without), and the emulator, the DUT shim and the gateway
never touch MF4. So a program started as itself defers the engine before python-can is imported
(:func:`defer_mf4_engine`, called by :func:`dbc.lifecycle.run_program`): python-can then loads
as it does where asammdf is not installed (its MF4 reader and writer raise when used).

Deferred is not lost. :func:`restore_mf4_engine` (called before any MF4 log is opened, by
``bench.run.recorder.require_mf4``) loads asammdf and rebinds python-can's MF4 reader and writer,
in its module, its package, and its suffix tables, so a program that meets an ``.mf4`` file later
(a run directory recorded in MF4, say) still reads and writes it. A command line that names an
``.mf4`` file or format never defers at all. Standard library only.
"""

from __future__ import annotations

import importlib
import sys
from typing import Iterable

ENGINE = "asammdf"
"""The optional engine python-can's ``can.io.mf4`` imports eagerly."""

_TABLES = (("can.io.logger", "MESSAGE_WRITERS", "MF4Writer"), ("can.io.player", "MESSAGE_READERS", "MF4Reader"))


def names_mf4(argv: Iterable[str]) -> bool:
    """Whether a command line names an MF4 file or format (``x.mf4``, ``--log-format .mf4``)."""
    return any(str(a).lower().rstrip("/").endswith(".mf4") for a in argv)


def deferred() -> bool:
    """Whether the MF4 engine is deferred in this process."""
    return ENGINE in sys.modules and sys.modules[ENGINE] is None


def defer_mf4_engine(argv: Iterable[str] = ()) -> bool:
    """Mark asammdf absent for python-can's import (True), unless python-can or asammdf is already
    imported or ``argv`` names MF4 (False: nothing changed)."""
    if "can" in sys.modules or ENGINE in sys.modules or names_mf4(argv):
        return False
    sys.modules[ENGINE] = None  # the import system's "not importable here" (raises ImportError)
    return True


def restore_mf4_engine() -> None:
    """Undo :func:`defer_mf4_engine`: asammdf importable again, and python-can's MF4 reader and
    writer the real ones if python-can was imported meanwhile. A no-op when nothing was deferred."""
    if not deferred():
        return
    del sys.modules[ENGINE]
    mf4 = sys.modules.get("can.io.mf4")
    if mf4 is None:  # python-can not imported yet: its own import finds asammdf
        return
    mf4 = importlib.reload(mf4)
    for module_name, table_name, cls_name in _TABLES:
        cls = getattr(mf4, cls_name)
        module = sys.modules.get(module_name)
        if module is not None:
            getattr(module, table_name)[".mf4"] = cls
            setattr(module, cls_name, cls)
        for package in ("can.io", "can"):
            if package in sys.modules:
                setattr(sys.modules[package], cls_name, cls)


def mf4_available() -> bool:
    """Whether python-can can read and write MF4 here: the engine restored if it was deferred, and
    installed (``importlib.util.find_spec``)."""
    import importlib.util

    restore_mf4_engine()
    return importlib.util.find_spec(ENGINE) is not None
