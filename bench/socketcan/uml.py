"""A user-mode Linux guest: its init script, boot, lease, attach, shutdown, and commands inside it.

Where the host kernel has no CAN, one guest is booted with the host file system as its root
(hostfs): the kernel (:mod:`bench.socketcan.kernel`) runs as an ordinary process, its init
script mounts what the guest needs and starts the command server (``python -m
bench.socketcan.guest serve``), which loads the CAN modules, creates the channels and then runs
the commands host processes drop into its spool directory, concurrently if wanted, with their
exit status, stdout and stderr written back to files the host reads. Paths are the same on both
sides, so the host's venv, source tree and ``/tmp`` work unchanged inside the guest.

A guest owned by a process halts by itself when that process stops renewing its lease; one
left running (``detach``, ``imu-bench vcan up``) is re-attached only if it is the process we
booted (:func:`bench.socketcan.trust.is_our_guest`). On CPUs whose XSAVE area outgrows the
kernel's buffer the kernel runs with the preload shim of :mod:`bench.socketcan.xstate`.

Stdlib only, and nothing of ours but ``bench.errors`` and this package.
"""

from __future__ import annotations

import os
import secrets
import shutil
import signal
import subprocess
import threading
import time
from pathlib import Path
from typing import Mapping, Sequence

from bench.errors import SocketCANUnavailable
from bench.socketcan import trust
from bench.socketcan.guest import atomic_write_json as _atomic_write_json
from bench.socketcan.guest import first_line as _first_line
from bench.socketcan.guest import read_json as _read_json
from bench.socketcan.handles import GuestHandle
from bench.socketcan.host import CANFD_MTU, TXQUEUELEN, check_channels
from bench.socketcan.kernel import UmlKernel
from bench.socketcan.xstate import XSTATE_FAILURE, shim_digest_path

DEFAULT_MEM_MB = 1024
# Socket buffers inside the guest: a CAN frame costs about 1 KiB of socket memory (skb truesize),
# so the default 208 KiB holds ~200 frames, i.e. 0.3 s of the classic layout at 100 Hz. 4 MiB
# holds ~4000 frames: a receiver that is descheduled for a second loses nothing.
DEFAULT_RMEM_BYTES = 4 * 1024 * 1024
KERNEL_DEFAULT_RMEM_BYTES = 212992  # net.core.rmem_default of Linux 6.1 (the guest's kernel)
DEFAULT_BOOT_TIMEOUT_S = 90.0
# A guest owned by a process halts by itself when that process stops renewing its lease (killed,
# crashed): the host touches spool/lease every LEASE_S / 5, the guest's server checks its age.
LEASE_S = 15.0


_INIT_SH = """#!/bin/sh
# imu-can-bench: init of a user-mode Linux guest (written by bench/socketcan/uml.py)
umask 077  # spool, command output: private to the owner
PATH=/usr/local/sbin:/usr/local/bin:/usr/sbin:/usr/bin:/sbin:/bin
export PATH
SPOOL={spool}
off() {{ sync; halt -f 2>/dev/null || poweroff -f 2>/dev/null || echo o > /proc/sysrq-trigger; sleep 60; }}
fail() {{ echo "$*" > "$SPOOL/init-failed.tmp"; mv "$SPOOL/init-failed.tmp" "$SPOOL/init-failed"; off; }}
mount -t proc proc /proc || fail "mount -t proc failed"
mount -t sysfs sysfs /sys || fail "mount -t sysfs failed"
mkdir -p /dev/shm /dev/pts
mount -t tmpfs -o mode=1777 tmpfs /dev/shm || fail "mount tmpfs on /dev/shm failed"
mount -t devpts devpts /dev/pts 2>/dev/null
# the guest's own /run would hide a spool under the host's /run ($XDG_RUNTIME_DIR): carry it over
case "$SPOOL" in /run/*)
    mkdir -p /dev/shm/.imu-spool && mount --bind "$SPOOL" /dev/shm/.imu-spool || fail "cannot bind $SPOOL";;
esac
mount -t tmpfs -o mode=755 tmpfs /run || fail "mount tmpfs on /run failed"
case "$SPOOL" in /run/*)
    mkdir -p "$SPOOL" && mount --move /dev/shm/.imu-spool "$SPOOL" || {{ echo "cannot keep $SPOOL" >&2; off; }};;
esac
cd / || fail "cd / failed"
PYTHONPATH={pythonpath} {python} -m bench.socketcan.guest serve --spool "$SPOOL" \\
    > "$SPOOL/server.out" 2>&1 || fail "guest server exited with status $?: $(tail -n 1 "$SPOOL/server.out")"
off
"""


def _sh_quote(s: str) -> str:
    return "'" + s.replace("'", "'\"'\"'") + "'"


def guest_environment(env: Mapping[str, str] | None, python: str) -> dict[str, str]:
    """The environment of a guest command: ``env`` as given, or by default the variables of this
    process's environment that :data:`bench.socketcan.trust.ENV_ALLOW` names (never its secrets:
    they would be written to a spool file); with the interpreter's directory and the sbin
    directories on PATH."""
    out = trust.allowed_environment(os.environ) if env is None else dict(env)
    path = [p for p in out.get("PATH", "").split(os.pathsep) if p]
    head = [str(Path(python).parent)]
    tail = [d for d in ("/usr/local/sbin", "/usr/local/bin", "/usr/sbin", "/usr/bin", "/sbin", "/bin") if d not in path]
    out["PATH"] = os.pathsep.join([h for h in head if h not in path] + path + tail)
    out.setdefault("HOME", "/root")
    return out


class StaleGuest(SocketCANUnavailable):
    """A state directory names a guest that is not (or no longer) the one we booted there."""


def _nice(increment: int | None):
    """For Popen's preexec_fn: the guest's host processes at this niceness where permitted (a
    negative one needs root or CAP_SYS_NICE; refused, the guest runs at the default). The guest's
    one CPU is then served before normal host work, so its paced runs keep time beside a busy host."""
    if not increment:
        return None

    def apply() -> None:
        try:
            os.nice(increment)
        except OSError:
            pass

    return apply


class UmlGuest:
    """One booted user-mode Linux guest with its command server; see the module docstring."""

    def __init__(self, kernel: UmlKernel, channels: Sequence[str], work_dir: Path, *, python: str,
                 mem_mb: int = DEFAULT_MEM_MB, rmem_bytes: int = DEFAULT_RMEM_BYTES, shim: Path | None = None,
                 host_nice: int | None = None):
        if host_nice is not None and not -20 <= host_nice <= 19:
            raise SocketCANUnavailable(f"uml host_nice must be in -20..19, got {host_nice}")
        self.host_nice = host_nice
        if not 128 <= mem_mb <= 65536:
            raise SocketCANUnavailable(f"uml mem_mb must be in 128..65536, got {mem_mb}")
        if not 65536 <= rmem_bytes <= 1 << 30:
            raise SocketCANUnavailable(f"uml rmem_bytes must be in 65536..{1 << 30}, got {rmem_bytes}")
        self.kernel = kernel
        self.channels = check_channels(channels)
        self.work_dir = Path(work_dir)
        self.spool = self.work_dir / "spool"
        self.python = python
        self.mem_mb = mem_mb
        self.rmem_bytes = rmem_bytes
        self.shim = shim
        self.console = self.work_dir / "console.log"
        self.proc: subprocess.Popen | None = None
        self.pid: int | None = None
        self.boot_time_s: float | None = None
        self.info: dict = {}
        self.identity: tuple[list[str], int] | None = None  # (cmdline, start ticks) of the UML kernel

    # -- boot / attach / shutdown
    def boot(self, timeout_s: float = DEFAULT_BOOT_TIMEOUT_S, *, detach: bool = False) -> float:
        """Boot and wait for the command server; returns the boot time in seconds."""
        trust.private_dir(self.work_dir)
        for d in (self.spool, self.spool / "cmd", self.spool / "sig", self.spool / "run"):
            d.mkdir(mode=0o700, exist_ok=True)
        _atomic_write_json(self.spool / "config.json", {
            "channels": list(self.channels), "modules": [str(m) for m in self.kernel.modules],
            "rmem_bytes": self.rmem_bytes, "mtu": CANFD_MTU, "txqueuelen": TXQUEUELEN,
            "lease_s": None if detach else LEASE_S})
        if not detach:
            self._start_lease()
        init = self.work_dir / "init.sh"
        pkg_root = str(Path(__file__).resolve().parents[2])
        trust.write_private(init, _INIT_SH.format(spool=_sh_quote(str(self.spool)), python=_sh_quote(self.python),
                                                  pythonpath=_sh_quote(pkg_root)).encode())
        init.chmod(0o700)
        umid = f"imubench{os.getpid()}{secrets.token_hex(3)}"
        argv = [str(self.kernel.binary), f"mem={self.mem_mb}M", "root=/dev/root", "rootfstype=hostfs",
                "rootflags=/", "rw", f"init={init}", "con=null", "con0=fd:0,fd:1", f"umid={umid}",
                f"uml_dir={self.work_dir}"]
        env = {k: v for k, v in os.environ.items() if k not in ("TMPDIR", "TMP", "TEMP", "LD_PRELOAD")}
        if self.shim is not None:
            if not trust.verified_file(self.shim, shim_digest_path(self.shim)):
                raise SocketCANUnavailable(f"refusing to preload {self.shim}: not the XSTATE shim this bench built "
                                           "(its SHA-256 differs from the one recorded)")
            env["LD_PRELOAD"] = str(self.shim)
        t0 = time.monotonic()
        fd = os.open(self.console, os.O_WRONLY | os.O_CREAT | os.O_TRUNC | os.O_NOFOLLOW, 0o600)
        with open(fd, "wb") as console:
            self.proc = subprocess.Popen(argv, stdin=subprocess.DEVNULL, stdout=console, stderr=subprocess.STDOUT,
                                         env=env, start_new_session=True, close_fds=True,
                                         preexec_fn=_nice(self.host_nice))
        self.pid = self.proc.pid
        deadline = t0 + timeout_s
        while True:
            ready = _read_json(self.spool / "ready.json")
            if ready is not None:
                break
            failed = self.spool / "init-failed"
            if failed.exists() or self.proc.poll() is not None or time.monotonic() > deadline:
                why = self._boot_failure(failed, timeout_s)
                self.kill()
                raise SocketCANUnavailable(why)
            time.sleep(0.02)
        self.boot_time_s = time.monotonic() - t0
        self.info = ready
        ident = trust.process_identity(self.pid)
        if ident is None:
            why = self._boot_failure(self.spool / "init-failed", timeout_s)
            self.kill()
            raise SocketCANUnavailable(why)
        self.identity = ident  # what attach() and kill() check a pid against before trusting it
        _atomic_write_json(self.work_dir / "state.json", {
            "uml_pid": self.pid, "argv": ident[0], "start_ticks": ident[1], "binary": str(self.kernel.binary),
            "version": self.kernel.version, "channels": list(self.channels), "python": self.python,
            "boot_time_s": self.boot_time_s, "started": time.time()})
        if detach:
            self.proc = None  # leave it running after this process exits
        return self.boot_time_s

    def _start_lease(self) -> None:
        lease = self.spool / "lease"
        lease.touch()
        self._lease_stop = threading.Event()

        def renew() -> None:
            while not self._lease_stop.wait(LEASE_S / 5):
                try:
                    os.utime(lease)
                except OSError:
                    return

        self._lease_thread = threading.Thread(target=renew, name="uml-lease", daemon=True)
        self._lease_thread.start()

    def _stop_lease(self) -> None:
        stop = getattr(self, "_lease_stop", None)
        if stop is not None:
            stop.set()
            self._lease_thread.join(5.0)
            self._lease_stop = None

    def _boot_failure(self, failed: Path, timeout_s: float) -> str:
        if failed.exists():
            return f"user-mode Linux guest setup failed: {_first_line(failed.read_text())} (log: {self.console})"
        text = self.console.read_text(errors="replace") if self.console.exists() else ""
        if XSTATE_FAILURE in text:
            return XSTATE_FAILURE
        for needle in ("Kernel panic", "not syncing", "Failed to", "error", "Error"):
            for line in reversed(text.splitlines()):
                if needle in line:
                    return f"user-mode Linux guest did not start: {line.strip()} (log: {self.console})"
        if self.proc is not None and self.proc.poll() is not None:
            return (f"user-mode Linux exited with status {self.proc.returncode} before its command server "
                    f"started (log: {self.console})")
        return f"user-mode Linux guest not ready after {timeout_s} s (log: {self.console})"

    @classmethod
    def attach(cls, work_dir: Path, kernel: UmlKernel | None = None) -> "UmlGuest":
        """A handle on a guest booted earlier (by another process) in ``work_dir``."""
        work_dir = trust.private_dir(Path(work_dir))
        state = _read_json(work_dir / "state.json")
        if state is None:
            raise SocketCANUnavailable(f"no user-mode Linux guest in {work_dir} (run 'imu-bench vcan up' first)")
        ours, why = trust.is_our_guest(state, work_dir)
        if not ours:
            raise StaleGuest(f"not trusting {work_dir / 'state.json'}: {why}; treating it as stale")
        if kernel is None:
            kernel = UmlKernel(binary=Path(state["binary"]), version=state["version"], modules_dir=Path(),
                               modules=())
        g = cls(kernel, state["channels"], work_dir, python=state["python"])
        g.pid = int(state["uml_pid"])
        g.identity = ([str(a) for a in state["argv"]], int(state["start_ticks"]))
        g.boot_time_s = state.get("boot_time_s")
        g.info = _read_json(g.spool / "ready.json") or {}
        if not g.alive() or (g.spool / "stopped").exists():
            raise SocketCANUnavailable(f"the user-mode Linux guest in {work_dir} (pid {g.pid}) is not running")
        return g

    def alive(self) -> bool:
        if self.proc is not None:
            return self.proc.poll() is None
        return self.pid is not None and self._is_ours()

    def _is_ours(self) -> bool:
        """A pid we did not start (attached) is ours only while its cmdline and start time are the guest's."""
        return self.identity is not None and trust.process_identity(self.pid) == tuple(self.identity)

    def shutdown(self, timeout_s: float = 20.0) -> None:
        """Stop the command server (its commands get SIGTERM, then SIGKILL) and halt the guest."""
        if self.pid is None:
            return
        if self.alive():
            try:
                (self.spool / "shutdown").touch()
            except OSError:
                pass
            deadline = time.monotonic() + timeout_s
            while self.alive() and time.monotonic() < deadline:
                time.sleep(0.02)
        self.kill()

    def kill(self) -> None:
        """Kill the UML kernel and its host processes (one process group, ours)."""
        self._stop_lease()
        if self.pid is None:
            return
        if self.alive():  # our child, or a pid whose cmdline and start time are the guest's
            try:
                os.killpg(self.pid, signal.SIGKILL)
            except (ProcessLookupError, PermissionError):
                pass
        if self.proc is not None:
            try:
                self.proc.wait(10)
            except subprocess.TimeoutExpired:
                pass
        self.pid = None if not self.alive() else self.pid

    # -- commands
    def submit(self, cmd: Sequence[str], *, env: Mapping[str, str] | None, cwd: str | os.PathLike | None,
               start_timeout_s: float = 30.0) -> GuestHandle:
        argv = [os.fspath(a) for a in cmd]
        if not argv:
            raise ValueError("command must not be empty")
        if not self.alive():
            raise SocketCANUnavailable(f"the user-mode Linux guest is not running (log: {self.console})")
        cmd_id = f"{os.getpid()}-{time.monotonic_ns()}-{secrets.token_hex(3)}"
        run_dir = self.spool / "run" / cmd_id
        run_dir.mkdir(mode=0o700)
        _atomic_write_json(self.spool / "cmd" / f"{cmd_id}.json", {
            "argv": argv, "env": guest_environment(env, self.python),
            "cwd": os.fspath(cwd) if cwd is not None else os.getcwd()})
        deadline = time.monotonic() + start_timeout_s
        while True:
            started = _read_json(run_dir / "started.json")
            if started is not None:
                break
            if not self.alive():
                raise SocketCANUnavailable(f"the user-mode Linux guest died before starting {argv[0]} "
                                           f"(log: {self.console})")
            if time.monotonic() > deadline:
                raise SocketCANUnavailable(f"the guest's command server did not start {argv[0]} within "
                                           f"{start_timeout_s} s (log: {self.spool / 'server.out'})")
            time.sleep(0.005)
        if "error" in started:
            shutil.rmtree(run_dir, ignore_errors=True)
            raise OSError(started.get("errno", 0), f"{started['error']} (inside the user-mode Linux guest)",
                          argv[0])
        return GuestHandle(self, cmd_id, argv, run_dir, int(started["pid"]))
