"""Sessions: where the channels exist for a while, and commands run beside them.

Two providers, one API::

    status = detect()                       # ProviderStatus(kind="native"|"uml"|"none", reason)
    with SocketCANSession(("vcan0", "vcan1")) as s:       # boots one guest if needed
        h = s.spawn(["candump", "-L", "vcan0"])            # background, in the guest
        r = s.run(["cansend", "vcan0", "123#00"], timeout_s=10)   # CompletedProcess
        h.interrupt(); h.wait(5)
    exec_command(["python", "-c", "..."], timeout_s=30)    # one-off: channels up, run, down

:class:`HostSession` runs commands on this host (a real CAN interface, or native vcan);
:class:`SocketCANSession` also brings the channels up: natively (:mod:`bench.socketcan.native`)
where the kernel has vcan, else inside one user-mode Linux guest (:mod:`bench.socketcan.uml`).
``work_dir`` is the session's private state directory (the guest's spool, console, the XSTATE
shim); without one a fresh private temporary directory is made and removed on close.

Nothing here reads configuration: the command-line front end is ``bench/cli/vcan.py``, the
pytest fixtures are ``bench/socketcan/fixtures.py``, the measurements ``bench/perf/socketcan.py``.
"""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path
from typing import Mapping, Sequence

from bench.errors import SocketCANUnavailable
from bench.socketcan import trust
from bench.socketcan.handles import CommandHandle, GuestHandle, HostHandle
from bench.socketcan.host import DEFAULT_CHANNELS, HostEnv, check_channels
from bench.socketcan.kernel import UmlKernel, apt_install, find_uml
from bench.socketcan.native import native_down, native_up
from bench.socketcan.status import detect, uml_status
from bench.socketcan.uml import DEFAULT_BOOT_TIMEOUT_S, DEFAULT_MEM_MB, DEFAULT_RMEM_BYTES, UmlGuest
from bench.socketcan.xstate import SHIM_PACKAGES, XSTATE_FAILURE, build_xstate_shim


class HostSession:
    """Commands on this host, no channel management (a real CAN interface, or native vcan)."""

    kind = "host"
    python = sys.executable

    def __init__(self, channels: Sequence[str] = (), *, work_dir: str | os.PathLike | None = None):
        self.channels = tuple(channels)
        self._own_dir = work_dir is None
        self.work_dir = Path(work_dir) if work_dir is not None else None
        self._n = 0
        self.boot_time_s = 0.0

    def start(self) -> "HostSession":
        if self.work_dir is None:
            self.work_dir = Path(tempfile.mkdtemp(prefix="imu-bench-cmd-"))  # 0700, a fresh random name
        else:
            self.work_dir = trust.private_dir(self.work_dir)
        return self

    def __enter__(self):
        return self.start()

    def __exit__(self, *exc) -> None:
        self.close()

    def close(self) -> None:
        if self._own_dir and self.work_dir is not None:
            shutil.rmtree(self.work_dir, ignore_errors=True)
            self.work_dir = None

    def spawn(self, cmd: Sequence[str], *, env: Mapping[str, str] | None = None,
              cwd: str | os.PathLike | None = None) -> CommandHandle:
        if self.work_dir is None:
            raise RuntimeError("session not started")
        argv = [os.fspath(a) for a in cmd]
        if not argv:
            raise ValueError("command must not be empty")
        self._n += 1
        run_dir = self.work_dir / f"cmd{self._n}"
        run_dir.mkdir()
        return HostHandle(argv, run_dir, env=env, cwd=cwd)

    def run(self, cmd: Sequence[str], *, timeout_s: float, env: Mapping[str, str] | None = None,
            cwd: str | os.PathLike | None = None, check: bool = False) -> subprocess.CompletedProcess:
        """Run to completion: ``CompletedProcess(args, returncode, stdout, stderr)``.

        On timeout the command is killed and :class:`subprocess.TimeoutExpired` raised; with
        ``check`` a non-zero status raises :class:`subprocess.CalledProcessError`.
        """
        h = self.spawn(cmd, env=env, cwd=cwd)
        try:
            h.wait(timeout_s)
        except subprocess.TimeoutExpired:
            h.kill()
            try:
                h.wait(10.0)
            except subprocess.TimeoutExpired:
                pass
            raise subprocess.TimeoutExpired(h.args, timeout_s, h.stdout, h.stderr) from None
        res = h.result()
        self.discard(h)
        if check:
            res.check_returncode()
        return res

    def discard(self, h: CommandHandle) -> None:
        """Delete a finished command's output files."""
        shutil.rmtree(h.stdout_path.parent, ignore_errors=True)


class SocketCANSession(HostSession):
    """Channels with a real kernel SocketCAN stack for the life of the session.

    ``kind`` None picks what :func:`detect` says (native, else user-mode Linux); ``"native"``
    or ``"uml"`` forces one. With ``install`` the UML packages are installed when missing (root
    on Debian). Native channels that this session created are deleted on close; a UML guest is
    halted on close (unless ``detach``: then it keeps running for :meth:`attach`).
    """

    def __init__(self, channels: Sequence[str] = DEFAULT_CHANNELS, *, kind: str | None = None,
                 host: HostEnv | None = None, install: bool = False, work_dir: str | os.PathLike | None = None,
                 python: str | None = None, mem_mb: int = DEFAULT_MEM_MB, rmem_bytes: int = DEFAULT_RMEM_BYTES,
                 boot_timeout_s: float = DEFAULT_BOOT_TIMEOUT_S, detach: bool = False, host_nice: int | None = None):
        super().__init__(check_channels(channels), work_dir=work_dir)
        if kind not in (None, "native", "uml"):
            raise SocketCANUnavailable(f"socketcan kind must be native or uml, got {kind!r}")
        self.requested_kind = kind
        self.kind = "none"
        self.reason = ""
        self.host = host or HostEnv.current()
        self.install = install
        self.python = python or sys.executable
        self.mem_mb = mem_mb
        self.rmem_bytes = rmem_bytes
        self.boot_timeout_s = boot_timeout_s
        self.detach = detach
        self.host_nice = host_nice  # a booted guest's niceness on the host, where permitted (UmlGuest)
        self.guest: UmlGuest | None = None
        self._created: list[str] = []

    @classmethod
    def attach(cls, work_dir: str | os.PathLike) -> "SocketCANSession":
        """A session on a guest left running by ``SocketCANSession(..., detach=True)``.

        Closing it leaves the guest running; ``session.guest.shutdown()`` halts it."""
        guest = UmlGuest.attach(Path(work_dir))
        s = cls(guest.channels, kind="uml", work_dir=work_dir, python=guest.python, detach=True)
        s.guest, s.kind, s.boot_time_s = guest, "uml", guest.boot_time_s or 0.0
        s.reason = f"attached to the user-mode Linux guest in {work_dir} (pid {guest.pid})"
        s._own_dir = False
        return s

    def start(self) -> "SocketCANSession":
        status = detect(self.channels, host=self.host)
        want = self.requested_kind or status.kind
        if want == "none":
            raise SocketCANUnavailable(status.reason)
        if want == "native":
            if status.kind != "native":
                raise SocketCANUnavailable(f"native vcan unavailable: {status.reason}")
            super().start()
            self._created = native_up(self.channels, host=self.host)
            self.kind, self.reason = "native", status.reason
            return self
        # user-mode Linux
        if status.kind != "uml":  # forced on a machine that has native vcan
            status = uml_status(self.host, "user-mode Linux requested")
            if status.kind == "none":
                raise SocketCANUnavailable(status.reason)
        kernel = status.uml
        if status.install or kernel is None:
            if not status.install:
                raise SocketCANUnavailable(f"user-mode Linux unavailable: {status.reason}")
            if not self.install:
                raise SocketCANUnavailable(f"user-mode Linux needs {' '.join(status.install)}, not installed; "
                                           f"nothing runs apt-get unless asked: 'imu-bench vcan up --install', "
                                           f"or {trust.ENV_INSTALL}=1 for the tests and CI")
            apt_install(status.install, self.host)
            kernel, why = find_uml(self.host)
            if kernel is None:
                raise SocketCANUnavailable(f"after installing {' '.join(status.install)}: {why}")
        super().start()
        shim = build_xstate_shim(self.work_dir, self.host)
        try:
            self.boot_time_s = self._boot(kernel, shim)
        except SocketCANUnavailable as err:
            if str(err) != XSTATE_FAILURE:
                raise
            if shim is not None or not (self.install and self.host.is_root and self.host.is_debian):
                raise SocketCANUnavailable(
                    "user-mode Linux cannot restore this CPU's XSAVE state ('ptrace set fp regs failed'); "
                    "the bench's LD_PRELOAD shim needs a C compiler: apt-get install -y gcc libc6-dev "
                    f"(or ask the bench to: --install, {trust.ENV_INSTALL}=1)") from None
            apt_install(SHIM_PACKAGES, self.host)
            shim = build_xstate_shim(self.work_dir, self.host)
            self.boot_time_s = self._boot(kernel, shim)
        self.kind = "uml"
        self.reason = status.reason
        return self

    def _boot(self, kernel: UmlKernel, shim: Path | None) -> float:
        self.guest = UmlGuest(kernel, self.channels, self.work_dir, python=self.python, mem_mb=self.mem_mb,
                              rmem_bytes=self.rmem_bytes, shim=shim, host_nice=self.host_nice)
        for leftover in ("ready.json", "init-failed"):
            (self.guest.spool / leftover).unlink(missing_ok=True)
        return self.guest.boot(self.boot_timeout_s, detach=self.detach)

    def close(self) -> None:
        if self.guest is not None:
            if not self.detach:
                self.guest.shutdown()
            self.guest = None
        if self._created:
            created, self._created = self._created, []
            native_down(created, host=self.host)
        if not self.detach:
            super().close()

    def spawn(self, cmd: Sequence[str], *, env: Mapping[str, str] | None = None,
              cwd: str | os.PathLike | None = None) -> CommandHandle:
        if self.guest is None:
            return super().spawn(cmd, env=env, cwd=cwd)
        return self.guest.submit(cmd, env=env, cwd=cwd)

    def discard(self, h: CommandHandle) -> None:
        if isinstance(h, GuestHandle):
            shutil.rmtree(h.run_dir, ignore_errors=True)
        else:
            super().discard(h)

    def describe(self) -> str:
        boot = f", booted in {self.boot_time_s:.2f} s" if self.kind == "uml" and self.boot_time_s else ""
        return f"{self.kind} ({', '.join(self.channels)}{boot}): {self.reason}"


def exec_command(cmd: Sequence[str], *, channels: Sequence[str] = DEFAULT_CHANNELS, timeout_s: float,
                 env: Mapping[str, str] | None = None, cwd: str | os.PathLike | None = None,
                 kind: str | None = None, install: bool = False, host: HostEnv | None = None
                 ) -> subprocess.CompletedProcess:
    """Run one command where the channels exist (natively, or in a one-off UML guest)."""
    with SocketCANSession(channels, kind=kind, install=install, host=host) as s:
        return s.run(cmd, timeout_s=timeout_s, env=env, cwd=cwd)


exec = exec_command  # noqa: A001 - the provider's documented name: socketcan.exec(cmd, ...)
