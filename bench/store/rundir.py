"""A run's directory and files: owned run directories, atomic writes, write probes.

Standard library only. The signal guard (SIGINT / SIGTERM over a command's whole life) is in
:mod:`bench.sigguard`.

- :func:`claim` makes or takes a run directory: locked (``flock`` on ``.lock`` inside it, held
  for the whole run), refused when another run holds it or when it holds a previous run (unless
  ``force``; a forced replacement moves the previous run aside in one rename and deletes it only
  once the new run is committed).
- :func:`atomic_write_text` writes a file whole or not at all (temporary file in the same
  directory, fsync, ``os.replace``).
"""

from __future__ import annotations

import contextlib
import errno
import fnmatch
import os
import shutil
import stat
import tempfile
from pathlib import Path

from bench.sigguard import one_line

LOCK_NAME = ".lock"
# what a run writes at the top of its directory (a forced replacement deletes nothing else)
RUN_FILE_PATTERNS = ("manifest.json", "result.json", "*.json", "frames.*", "truth.csv", "timeline.csv", "plot.png",
                     "*.out", "*.ready", "*.tmp", LOCK_NAME)


# ------------------------------------------------------------------ atomic writes and write probes

@contextlib.contextmanager
def atomic_open(path: Path, mode: str = "w", **kw):
    """A file that appears at ``path`` whole or not at all: temporary file beside it, fsync, rename.

    A target that exists and is not a regular file (``/dev/stdout``, a FIFO) is written in place:
    replacing a device node with a file would change the host.
    """
    path = Path(path)
    try:
        st = os.stat(path)
    except FileNotFoundError:
        st = None
    if st is not None and not stat.S_ISREG(st.st_mode):
        with open(path, mode, **kw) as f:
            yield f
            f.flush()
        return
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
        with os.fdopen(fd, mode, **kw) as f:
            yield f
            f.flush()
            os.fsync(f.fileno())
        os.chmod(tmp, 0o644)
        os.replace(tmp, path)
    except BaseException:
        with contextlib.suppress(OSError):
            os.unlink(tmp)
        raise
    _fsync_dir(path.parent)


def atomic_write_text(path: Path, text: str) -> None:
    """Write ``text`` to ``path`` whole or not at all (see :func:`atomic_open`)."""
    with atomic_open(path) as f:
        f.write(text)


def _fsync_dir(d: Path) -> None:
    with contextlib.suppress(OSError):
        fd = os.open(d, os.O_RDONLY | os.O_DIRECTORY)
        try:
            os.fsync(fd)
        finally:
            os.close(fd)


def _reason(err: OSError) -> str:
    return err.strerror or str(err)


def check_output_file(path: Path, flag: str) -> None:
    """Refuse, before any work, an output file that cannot be written (one line, names ``flag``).

    Checks: not a directory; its directory exists (or can be made: the nearest existing ancestor
    is a directory) and takes a new file (a write probe); an existing non-regular target
    (``/dev/stdout``) must be writable.
    """
    from bench.errors import InputError

    path = Path(path)
    if path.is_dir():
        raise InputError(f"{flag} {path}: is a directory, not a file")
    if path.exists() and not path.is_file():
        if not os.access(path, os.W_OK):
            raise InputError(f"{flag} {path}: not writable")
        return
    parent = path.parent
    anc = parent
    while not anc.exists():
        if anc.parent == anc:
            break
        anc = anc.parent
    if not anc.is_dir():
        raise InputError(f"{flag} {path}: {anc} is a file, not a directory")
    if anc != parent:
        return  # its directory will be made; the ancestor's probe below stands for it
    try:
        fd, tmp = tempfile.mkstemp(dir=parent, prefix=".imu-bench-probe-")
        os.close(fd)
        os.unlink(tmp)
    except OSError as err:
        raise InputError(f"{flag} {path}: cannot write in {parent}: {_reason(err)}") from None


# ------------------------------------------------------------------ run directories

def is_run_file(name: str) -> bool:
    return any(fnmatch.fnmatchcase(name, p) for p in RUN_FILE_PATTERNS)


class RunDir:
    """A run directory this process owns: locked until :meth:`release`."""

    def __init__(self, path: Path, lock_fd: int, replaced: Path | None, created: bool = False):
        self.path = path
        self._lock_fd = lock_fd
        self.replaced = replaced  # the previous run, moved aside by --force, deleted on commit
        self.created = created  # this call made the directory (it was empty before in any case)

    def discard_if_nothing_recorded(self, log_name: str) -> bool:
        """A run that failed before its first frame leaves nothing behind: not even a "previous run".

        Only this run's files are here (the directory was empty or new when claimed); they are
        removed when the frames log is missing or empty. Returns whether they were.
        """
        log = self.path / log_name
        try:
            if log.exists() and log.stat().st_size > 0:
                return False
            for n in os.listdir(self.path):
                p = self.path / n
                if n != LOCK_NAME and p.is_file() and not p.is_symlink():
                    p.unlink()
            if self.created or self.replaced is not None:
                (self.path / LOCK_NAME).unlink(missing_ok=True)
                self.path.rmdir()
            self.created = False
        except OSError:
            return False
        if self.replaced is not None:  # --force: the previous run goes back where it was
            with contextlib.suppress(OSError):
                os.rename(self.replaced, self.path)
                self.replaced = None
        return True

    def commit(self) -> None:
        """The run's manifest is final: a previous run moved aside by ``force`` can go now."""
        if self.replaced is not None:
            shutil.rmtree(self.replaced, ignore_errors=True)
            self.replaced = None

    def release(self) -> None:
        if self._lock_fd is not None:
            with contextlib.suppress(OSError):
                os.close(self._lock_fd)  # closing drops the flock
            self._lock_fd = None
        if self.replaced is not None:
            # not committed: if the new run left nothing, put the previous one back
            try:
                left = [n for n in os.listdir(self.path) if n != LOCK_NAME]
                if not left:
                    os.unlink(self.path / LOCK_NAME)
                    os.rmdir(self.path)
                    os.rename(self.replaced, self.path)
                    self.replaced = None
            except OSError:
                pass

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.release()


def _lock(path: Path, flag: str) -> int:
    import fcntl

    from bench.errors import InputError

    try:
        fd = os.open(path / LOCK_NAME, os.O_RDWR | os.O_CREAT | os.O_CLOEXEC, 0o644)
    except OSError as err:
        raise InputError(f"{flag} {path}: cannot write in the run directory: {_reason(err)}") from None
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except OSError as err:
        try:
            holder = os.pread(fd, 64, 0).decode(errors="replace").strip() or "?"
        except OSError:
            holder = "?"
        os.close(fd)
        if err.errno in (errno.EWOULDBLOCK, errno.EAGAIN, errno.EACCES):
            raise InputError(f"{flag} {path}: another run is using this directory (pid {holder}); "
                             "give another --out") from None
        raise InputError(f"{flag} {path}: cannot lock the run directory: {_reason(err)}") from None
    try:
        os.ftruncate(fd, 0)
        os.pwrite(fd, f"{os.getpid()}\n".encode(), 0)
    except OSError as err:
        os.close(fd)
        raise InputError(f"{flag} {path}: cannot write in the run directory: {_reason(err)}") from None
    return fd


def _make_dir(path: Path, flag: str) -> bool:
    """Make ``path`` (and its parents); True if this call made it."""
    from bench.errors import InputError

    if path.exists() and not path.is_dir():
        raise InputError(f"{flag} {path}: is a file, not a directory")
    anc = path
    while not anc.exists() and anc.parent != anc:
        anc = anc.parent
    if anc != path and not anc.is_dir():
        raise InputError(f"{flag} {path}: {anc} is a file, not a directory")
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        path.mkdir()
        return True
    except FileExistsError:
        if not path.is_dir():
            raise InputError(f"{flag} {path}: is a file, not a directory") from None
        return False
    except OSError as err:
        raise InputError(f"{flag} {path}: cannot create the run directory: {_reason(err)}") from None


def claim(path: Path, *, force: bool = False, flag: str = "--out") -> RunDir:
    """Make or take ``path`` as this run's directory, locked; refuse (InputError, one line) otherwise.

    - another run holds the lock: refused;
    - it holds anything but a lock file: refused, unless ``force`` and it is a previous run (a
      manifest.json and only the files a run writes): that run is renamed aside in one step
      (``<dir>.replaced-<pid>``) and deleted by :meth:`RunDir.commit`, so that no moment has the
      old run's files beside the new one's.
    """
    from bench.errors import InputError

    path = Path(path)
    created = _make_dir(path, flag)
    lock_was_there = (path / LOCK_NAME).exists()
    fd = _lock(path, flag)

    def refuse() -> None:  # a directory refused keeps nothing of this call: the lock file goes if it made it
        if not lock_was_there:
            try:
                os.unlink(path / LOCK_NAME)
            except OSError:
                pass
        os.close(fd)
    try:
        entries = sorted(n for n in os.listdir(path) if n != LOCK_NAME)
    except OSError as err:
        os.close(fd)
        raise InputError(f"{flag} {path}: cannot read the run directory: {_reason(err)}") from None
    if not entries:
        return RunDir(path, fd, None, created)
    is_run = "manifest.json" in entries or any(is_run_file(n) for n in entries)
    if not force:
        refuse()
        shown = ", ".join(entries[:3]) + (", ..." if len(entries) > 3 else "")
        if is_run:
            raise InputError(f"{flag} {path}: holds a previous run ({shown}); give a new directory, "
                             "or --force to replace it")
        raise InputError(f"{flag} {path}: is not empty ({shown}); give a new or empty directory")
    foreign = [n for n in entries if not (is_run_file(n) and (path / n).is_file() and not (path / n).is_symlink())]
    if foreign or "manifest.json" not in entries:
        refuse()
        what = f"holds {foreign[0]!r}, which no run writes" if foreign else "holds no manifest.json"
        raise InputError(f"{flag} {path}: --force replaces a previous run only, and this directory {what}; "
                         "remove it yourself or give another directory")
    aside = path.with_name(f"{path.name}.replaced-{os.getpid()}")
    try:
        os.rename(path, aside)  # one step: the lock file goes with it, still held
        path.mkdir()
    except OSError as err:
        os.close(fd)
        raise InputError(f"{flag} {path}: cannot move the previous run aside: {_reason(err)}") from None
    try:
        new_fd = _lock(path, flag)
    except BaseException:
        os.close(fd)
        raise
    os.close(fd)
    return RunDir(path, new_fd, aside)


def default_run_dir(root: Path, name: str, stamp: str) -> Path:
    """A fresh ``root/<name>-<stamp>-<n>``, made here (mkdir without exist_ok: never shared)."""
    from bench.errors import InputError

    root = Path(root)
    try:
        root.mkdir(parents=True, exist_ok=True)
    except OSError as err:
        raise InputError(f"cannot create the runs directory {root}: {_reason(err)}") from None
    for n in range(1, 10_000):
        p = root / f"{name}-{stamp}-{n}"
        try:
            p.mkdir()
            return p
        except FileExistsError:
            continue
        except OSError as err:
            raise InputError(f"cannot create the run directory {p}: {_reason(err)}") from None
    raise InputError(f"cannot find a free run directory name under {root} for {name}-{stamp}")


def mark_failed(path: Path, err: BaseException) -> None:
    """A run that stopped on an error must not keep a manifest saying "running": say "failed" and why."""
    import datetime as _dt
    import json

    try:
        content = json.loads(Path(path).read_text())
    except (OSError, ValueError):
        return
    if content.get("status") != "running":
        return
    content.update(status="failed", error=one_line(err), ended_utc=_dt.datetime.now(_dt.timezone.utc).isoformat())
    with contextlib.suppress(OSError):
        atomic_write_text(Path(path), json.dumps(content, indent=2, default=str) + "\n")
