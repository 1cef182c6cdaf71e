"""Where a campaign's runs execute: one task function and three engines behind one small interface.

- :func:`run_task` runs one planned run in whatever process it lands in and returns a small
  plain dict (the row's material): results only in a private temporary directory, deleted
  afterwards, unless the campaign keeps its runs (then ``OUT/runs/<key>/``, one per run: no two
  runs ever share a directory). It never raises: a run that raises comes back as an error.
- :class:`LocalPool` (the default): ``concurrent.futures.ProcessPoolExecutor`` over
  ``forkserver`` (``spawn`` where there is none) with the bench preloaded, ``workers`` processes.
- :class:`DaskEngine`: a Dask distributed cluster, ``"local"`` for a ``LocalCluster`` of worker
  processes on this machine, or ``tcp://host:port`` of a running scheduler. Dask is imported
  only here, only on this path (the ``dask`` extra).
- :class:`InlineEngine` (``workers = 0``): runs in the coordinating process, one after another
  (for debugging and for tests that patch the runner).

Every engine's ``submit(task)`` returns a ``concurrent.futures.Future`` of :func:`run_task`'s dict.
"""

from __future__ import annotations

import concurrent.futures as cf
import contextlib
import datetime as _dt
import os
import platform
import shutil
import signal
import socket
import tempfile
import time
from pathlib import Path
from typing import Any

from bench.campaign.keys import CampaignError

CONNECT_TIMEOUT_S = 10.0
"""How long a Dask scheduler may take to answer once its port accepts connections."""
ANGLES = ("roll", "pitch", "heading")


class SchedulerError(CampaignError):
    """The Dask scheduler cannot be reached, or Dask is not installed."""


def _result_dict(r) -> dict:
    """``runner.run``'s result as a dict, whether it is a dict or a typed result with ``to_json()``."""
    return r.to_json() if hasattr(r, "to_json") else r


def compact(result: dict) -> dict:
    """The figures a results row needs, from a run's result.json dict (a few hundred bytes)."""
    final = (result.get("thresholds") or {}).get("final") or {}
    out: dict[str, Any] = {"verdict": result.get("verdict"), "reasons": list(result.get("reasons") or []),
                           "t_end_s": result.get("t_end_s"), "alignment_state": result.get("alignment_state"),
                           "realtime_factor": (result.get("run") or {}).get("realtime_factor")}
    for a in ANGLES:
        out[f"{a}_err_rad"] = (result.get("error") or {}).get(f"{a}_rad")
        out[f"{a}_pred_rad"] = (result.get("predicted") or {}).get(f"{a}_rad")
        out[f"{a}_band_rad"] = (result.get("tolerance") or {}).get(f"{a}_rad")
        out[f"{a}_sigma_rad"] = (final.get(a) or {}).get("sigma_rad")
        out[f"{a}_bounded_rad"] = (final.get(a) or {}).get("bounded_rad")
    return out


def run_task(task: dict) -> dict:
    """Run one planned run (``task``: key, name, scenario data, run_dir or None); never raises."""
    from bench.sigguard import one_line

    t0 = time.perf_counter()
    out: dict[str, Any] = {"key": task["key"], "ok": False, "result": None, "error": None, "interrupted": None,
                           "host": platform.node(), "worker": f"{platform.node()}:{os.getpid()}"}
    keep = task.get("run_dir") is not None
    run_dir = Path(task["run_dir"]) if keep else Path(tempfile.mkdtemp(prefix=f"imu-bench-run-{task['key'][:12]}-"))
    try:
        from bench.run import runner
        from bench.scenario import scenario_from_dict

        scenario = scenario_from_dict(task["scenario"], name=task["name"])
        # a run that is not kept needs no log and no plot: results only (the verdict is the same)
        opts = runner.RunOptions(out_dir=run_dir, plot=keep, progress=False, force=keep, results_only=not keep,
                                 extra_manifest={"campaign": task.get("campaign"), "run_key": task["key"]})
        out["result"] = compact(_result_dict(runner.run(scenario, opts)))
        out["ok"] = True
    except BaseException as err:  # noqa: BLE001 - every failure is the row's error, the campaign goes on
        out["error"] = f"{type(err).__name__}: {one_line(err)}"
        out["interrupted"] = getattr(err, "signal_name", None)
        if not isinstance(err, Exception) and out["interrupted"] is None:
            out["interrupted"] = "SIGINT"
    finally:
        if not keep:
            shutil.rmtree(run_dir, ignore_errors=True)
    out["wall_s"] = time.perf_counter() - t0
    out["finished_utc"] = _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds")
    return out


def _worker_init(coordinator_pid: int | None = None) -> None:
    # Ctrl-C reaches the whole process group: a worker between runs ignores it (a run in progress
    # stops at its next sample through the runner's own handlers); the coordinator decides
    with contextlib.suppress(ValueError, OSError):
        signal.signal(signal.SIGINT, signal.SIG_IGN)
    if coordinator_pid is not None:  # a coordinator killed outright (SIGKILL) must not leave workers behind
        import threading

        threading.Thread(target=_exit_with, args=(coordinator_pid,), daemon=True, name="coordinator-watch").start()


def _exit_with(pid: int, period_s: float = 1.0) -> None:
    while True:
        time.sleep(period_s)
        try:
            os.kill(pid, 0)
        except ProcessLookupError:
            os._exit(1)
        except OSError:
            pass


def _noop(x: Any = None) -> Any:
    """A task that does nothing: the engines' dispatch overhead (bench.perf.campaign)."""
    return x


class InlineEngine:
    """Runs each task at submit, in this process (``workers = 0``)."""

    workers = 1
    name = "inline (in the coordinating process)"

    def submit(self, task: dict, fn=None) -> cf.Future:
        f: cf.Future = cf.Future()
        f.set_result((fn or run_task)(task))
        return f

    def close(self, abort: bool = False) -> None:
        pass


class LocalPool:
    """A process pool on this machine: ``workers`` processes, forkserver (or spawn) context."""

    def __init__(self, workers: int | None = None):
        import multiprocessing as mp

        self.workers = max(1, int(workers or os.cpu_count() or 1))
        methods = mp.get_all_start_methods()
        if "forkserver" in methods:
            ctx = mp.get_context("forkserver")
            ctx.set_forkserver_preload(["bench.campaign.execute", "bench.run.runner", "bench.oracle"])
        else:
            ctx = mp.get_context("spawn")
        self.name = f"local process pool, {self.workers} worker{'s' if self.workers != 1 else ''} ({ctx.get_start_method()})"
        self._ex = cf.ProcessPoolExecutor(max_workers=self.workers, mp_context=ctx, initializer=_worker_init,
                                           initargs=(os.getpid(),))

    def submit(self, task: dict, fn=None) -> cf.Future:
        return self._ex.submit(fn or run_task, task)

    def close(self, abort: bool = False) -> None:
        if not abort:
            self._ex.shutdown(wait=True)
            return
        procs = list(getattr(self._ex, "_processes", {}).values())
        self._ex.shutdown(wait=False, cancel_futures=True)
        for p in procs:  # SIGTERM: a run in progress stops at its next sample and cleans up
            with contextlib.suppress(Exception):
                p.terminate()
        deadline = time.monotonic() + 3.0
        for p in procs:
            with contextlib.suppress(Exception):
                p.join(max(0.0, deadline - time.monotonic()))
                if p.is_alive():
                    p.kill()
                    p.join(1.0)


def _check_reachable(address: str) -> None:
    """Refuse at once (one line) a tcp:// scheduler whose port does not accept connections."""
    from urllib.parse import urlsplit

    u = urlsplit(address)
    try:
        host, port = u.hostname, u.port
    except ValueError:
        host = port = None
    if not host or not port:
        raise SchedulerError(f"scheduler {address!r}: not an address; give tcp://HOST:PORT or 'local'")
    try:
        with socket.create_connection((host, port), timeout=CONNECT_TIMEOUT_S):
            pass
    except OSError as err:
        why = err.strerror or type(err).__name__
        raise SchedulerError(f"scheduler {address}: cannot reach the Dask scheduler: {why}") from None


class DaskEngine:
    """A Dask distributed cluster: ``"local"`` (a LocalCluster of worker processes) or an address."""

    def __init__(self, scheduler: str, workers: int | None = None):
        address = scheduler if "://" in scheduler or scheduler == "local" else f"tcp://{scheduler}"
        if address != "local":
            if not address.startswith(("tcp://", "tls://")):
                raise SchedulerError(f"scheduler {scheduler!r}: give tcp://HOST:PORT (or tls://) or 'local'")
            _check_reachable(address)
        try:
            import logging

            from distributed import Client, LocalCluster
        except ImportError:
            raise SchedulerError(f"scheduler {scheduler}: Dask is not installed; "
                                 "pip install 'imu-can-bench[dask]'") from None
        self.cluster = None
        try:
            if address == "local":
                n = max(1, int(workers or os.cpu_count() or 1))
                self.cluster = LocalCluster(n_workers=n, threads_per_worker=1, processes=True,
                                            dashboard_address=None, silence_logs=logging.ERROR)
                self.client = Client(self.cluster, timeout=CONNECT_TIMEOUT_S)
            else:
                self.client = Client(address, timeout=CONNECT_TIMEOUT_S)
        except (OSError, TimeoutError) as err:
            if self.cluster is not None:
                self.cluster.close()
            raise SchedulerError(f"scheduler {scheduler}: no answer from the Dask scheduler: "
                                 f"{str(err).splitlines()[0] if str(err) else type(err).__name__}") from None
        threads = sum(w.get("nthreads", 1) for w in self.client.scheduler_info().get("workers", {}).values())
        self.workers = max(1, threads)
        self.name = (f"Dask LocalCluster, {self.workers} worker processes" if self.cluster is not None
                     else f"Dask scheduler {address}, {self.workers} worker threads at the start")
        self._pending: dict[int, Any] = {}
        self._n = 0

    def submit(self, task: dict, fn=None) -> cf.Future:
        out: cf.Future = cf.Future()
        out.set_running_or_notify_cancel()
        self._n += 1
        n = self._n
        key = f"imu-bench-{(task.get('key') if isinstance(task, dict) else None) or 'task'}"[:40] + f"-{n}"
        fut = self.client.submit(fn or run_task, task, pure=False, key=key)
        self._pending[n] = fut

        def done(f) -> None:  # in a thread of the client's: pass the outcome on, then let the cluster forget it
            try:
                out.set_result(f.result())
            except BaseException as err:  # noqa: BLE001 - a lost worker, a cancelled task: the caller's error row
                with contextlib.suppress(cf.InvalidStateError):
                    out.set_exception(err)
            finally:
                self._pending.pop(n, None)
                with contextlib.suppress(Exception):
                    f.release()

        fut.add_done_callback(done)
        return out

    def close(self, abort: bool = False) -> None:
        with contextlib.suppress(Exception):
            if abort and self._pending:
                self.client.cancel(list(self._pending.values()))
        with contextlib.suppress(Exception):
            self.client.close()
        if self.cluster is not None:
            with contextlib.suppress(Exception):
                self.cluster.close()


def open_engine(workers: int | None = None, scheduler: str | None = None):
    """The engine for ``workers`` (None: every core; 0: inline) or a Dask ``scheduler``."""
    if scheduler:
        return DaskEngine(scheduler, workers)
    if workers is not None and workers < 0:
        raise CampaignError(f"workers must be >= 0 (0: in this process), got {workers}")
    if workers == 0:
        return InlineEngine()
    return LocalPool(workers)
