"""Running cases on dask.distributed: a local cluster of worker processes, or any existing scheduler.

Each case is one ordinary ``activebelt simulate`` (or ``activebelt sil --bus virtual``) run in a
worker, through the library's front door as the command makes it (``activebelt.api``: the case's
command line read into a ``RunSpec``, run, written to the case's ``--out`` folder; a sil case is the
lock-step in-process SIL of ``make sil``); the summary is the run's own, never read back from disk.
The client stores each case's record as its future completes (``activebelt.campaign.store``), so an
interruption loses no finished case.

A worker that dies mid-case (killed, out of memory) makes the scheduler run that case again on
another worker (dask's ``distributed.scheduler.allowed-failures``); a case whose run fails is
recorded as failed with its one-line error and the others go on.

On a cluster of several machines the campaign folder must be on a file system every worker sees
under the same path (workers write the run folders; the client reads nothing from them).
"""

from __future__ import annotations

import contextlib
import logging
import os
import socket
import sys
import threading
import time

from activebelt.campaign.cases import Case, code_version
from activebelt.campaign.store import Store
from rt.errors import InputError

CONNECT_TIMEOUT_S = 10  # to reach a given scheduler
WORKER_WAIT_S = 60  # for the first worker of a given scheduler
CLUSTER_START_S = 120  # for the local cluster's scheduler and workers to start
SCHEMES = ("tcp://", "tls://", "inproc://", "ucx://", "ws://", "wss://")

# The campaign's own LocalCluster runs with these settings (its scheduler, nannies and workers; a given
# --scheduler's workers keep theirs: docs/CAMPAIGNS.md). Dask's defaults suit data-parallel work; for a
# CPU-bound case of ~0.6 s in a worker thread they cost 8-10 % against the same run in a plain process:
# - the worker's statistical profiler walks the task thread's stack every 10 ms on the event loop,
#   holding the GIL (the dashboard's profile; the campaign has no dashboard);
# - the event-loop health tick every 20 ms and the host metrics (psutil) every 500 ms wake the loop
#   thread, which takes the GIL from the case each time (dask's own tests use 500 ms for the tick);
# - MALLOC_TRIM_THRESHOLD_ (set for the worker processes to give freed memory back to the system)
#   also fixes glibc's mmap threshold, so every large array of a run is a fresh mmap and its pages
#   fault in again (~3000 page faults a case); a case's worker holds no data, so it keeps glibc's
#   defaults, as the ordinary command's process has them.
# - the memory monitor (spill, pause; the nanny's terminate) checks every 100 ms, each check a psutil
#   read on the loop thread: every 1 s still catches a case growing towards the limit (a case
#   allocates some 200 MB in all), at a tenth of the GIL hand-overs. Its thresholds and the heartbeats
#   are unchanged.
LOCAL_CLUSTER_CONFIG = {
    "distributed.worker.profile.enabled": False,
    "distributed.admin.tick.interval": "500ms",
    "distributed.admin.system-monitor.interval": "5s",
    "distributed.worker.memory.monitor-interval": "1s",
    "distributed.nanny.pre-spawn-environ.MALLOC_TRIM_THRESHOLD_": None,
    # workers forked from one forkserver that was started with SIGINT ignored (see _start_forkserver)
    "distributed.worker.multiprocessing-method": "forkserver",
}

# one case at a time per worker process: a case writes plot.png through matplotlib's pyplot, whose
# figures are per process, and a case's wall_s is then its own run's
_CASE_LOCK = threading.Lock()



def _one_line(text: str) -> str:
    return " ".join(text.split()).strip()


def _error_text(exc: BaseException) -> str:
    from rt.config import DesignError

    if isinstance(exc, InputError | DesignError):
        return _one_line(str(exc)) or "bad input"
    if isinstance(exc, OSError):
        name = f"{exc.filename}: " if exc.filename else ""
        return _one_line(f"{name}{exc.strerror or exc}")
    first = str(exc).strip().splitlines()[0] if str(exc).strip() else ""
    return _one_line(f"{type(exc).__name__}: {first}")


def run_inputs(command: str, inputs: dict, out_dir: str) -> dict:
    """Run a case (``simulate`` or ``sil`` with its ``activebelt.api.run_spec`` keywords, or ``bound``
    with its ``activebelt.bound_run.bound_spec`` keywords) into the run
    folder ``out_dir`` through ``activebelt.api``, as the command runs it (the spec, the run, the run
    folder); returns the summary as summary.json holds it."""
    from activebelt.api import run_spec, sil, simulate, write_run_folder
    from activebelt.campaign.cases import COMMANDS
    from sim.common.run_folder import RunFolder

    if command not in COMMANDS:
        raise InputError(f"a case runs {' or '.join(COMMANDS)}, not {command!r}")
    folder = RunFolder(out_dir)
    if command == "bound":
        from activebelt.bound_run import bound, bound_spec, write_bound_folder

        return write_bound_folder(folder, bound(bound_spec(**inputs)))
    if command == "sil":
        spec = run_spec(restraint="controlled", **inputs)  # what the sil command runs
        with folder:
            return write_run_folder(folder, sil(spec, folder))
    return write_run_folder(folder, simulate(run_spec(**inputs)))


def simulate_once(case, out_dir: str) -> str | None:
    """Run ``case`` (an ``activebelt.campaign.cases.Case``) into ``out_dir`` in this process
    (:func:`run_inputs`); None or the error (one line)."""
    try:
        run_inputs(case.run, case.inputs, out_dir)
    except Exception as exc:  # a case's failure is its record, not the campaign's
        return _error_text(exc)
    return None


def run_case(command: str, inputs: dict, out_dir: str, post=None) -> dict:
    """The worker's task: one simulate (sil, bound) run into ``out_dir`` and its summary.

    Parameters
    ----------
    command : {"simulate", "sil", "bound"}
    inputs : dict
        The run's ``activebelt.api.run_spec`` (a bound's ``bound_spec``) keywords (a case's
        :attr:`~Case.inputs`).
    out_dir : str
        The case's run folder (absolute).
    post : callable, optional
        ``post(out_dir) -> dict`` of extra figures of a successful run (the sensitivity criteria).

    Returns
    -------
    dict
        ``status`` ("ok" / "failed"), ``error``, ``summary`` (as summary.json holds it), ``extra``,
        ``wall_s``, ``worker`` (host:pid) and the worker's ``code_version``.
    """
    t0 = time.perf_counter()
    with _CASE_LOCK:
        summary, extra, error = None, None, None
        try:
            summary = run_inputs(command, inputs, out_dir)
            if post is not None:
                extra = post(out_dir)
        except Exception as exc:  # a case's failure is its record, not the campaign's
            error = _error_text(exc)  # a failed post step keeps the run's summary, as before
    return {
        "status": "ok" if error is None else "failed",
        "error": error,
        "summary": summary,
        "extra": extra,
        "wall_s": time.perf_counter() - t0,
        "worker": f"{socket.gethostname()}:{os.getpid()}",
        "code_version": code_version(),
    }


def warm_up() -> str:
    """Import what a case needs (run once on every worker before the cases: the first case's time is
    then a run's, not an import's)."""
    import activebelt.api  # noqa: F401
    import activebelt.bound_run  # noqa: F401
    import activebelt.reporting  # noqa: F401
    import activebelt.sil_run  # noqa: F401
    import sim.crash.simulate  # noqa: F401
    import sim.loop.closed_loop  # noqa: F401

    return code_version()


def check_scheduler_address(scheduler: str) -> None:
    """InputError (one line) unless ``scheduler`` looks like a dask address (checked before any work)."""
    if not scheduler.startswith(SCHEMES):
        raise InputError(f"--scheduler {scheduler!r}: expected an address such as tcp://HOST:PORT")
    if scheduler.startswith(("tcp://", "tls://")):
        rest = scheduler.split("://", 1)[1].rstrip("/")
        host, _, port = rest.rpartition(":") if not rest.endswith("]") else (rest, "", "")
        if host and (not port.isdigit() or not 0 < int(port) < 65536):
            raise InputError(f"--scheduler {scheduler!r}: expected HOST:PORT with a port 1..65535")


def probe_scheduler(scheduler: str, timeout_s: float = CONNECT_TIMEOUT_S) -> None:
    """InputError (one line) unless a dask scheduler answers at ``scheduler`` within ``timeout_s``:
    checked before any work (the campaign's one design, the sensitivity's nominal runs, any folder).

    dask's own ``Client(address, timeout=...)`` waits without end for a peer that accepts the
    connection but never speaks dask (another service on that port), so the handshake here is dask's
    ``identity`` message under one deadline for the connection and the answer."""
    import asyncio

    from distributed.comm import connect as dask_connect

    async def identity() -> dict:
        comm = await dask_connect(scheduler, timeout=timeout_s)
        try:
            await comm.write({"op": "identity", "reply": True})
            return await comm.read()
        finally:
            comm.abort()

    check_scheduler_address(scheduler)
    try:
        answer = asyncio.run(asyncio.wait_for(identity(), timeout_s))
    except (OSError, TimeoutError, ValueError) as exc:
        reason = _one_line(str(exc)) or f"no answer within {timeout_s:g} s"
        raise InputError(f"cannot reach the dask scheduler at {scheduler}: {reason}") from None
    except Exception as exc:  # a peer that speaks something else: dask's comm fails to decode it
        raise InputError(f"cannot reach the dask scheduler at {scheduler}: it does not answer as a dask "
                         f"scheduler ({type(exc).__name__})") from None
    if not isinstance(answer, dict) or answer.get("type") != "Scheduler":
        raise InputError(f"cannot reach the dask scheduler at {scheduler}: it does not answer as a dask "
                         f"scheduler")


def max_local_workers() -> int:
    """The largest ``--workers``: four processes per CPU (a case is single-threaded and CPU-bound, so
    more only wait; far more would take minutes to start at full CPU)."""
    return 4 * (os.cpu_count() or 1)


def check_workers(workers: int | None) -> None:
    """InputError (one line) for a local cluster larger than :func:`max_local_workers`."""
    if workers is not None and workers > max_local_workers():
        raise InputError(f"--workers {workers}: at most {max_local_workers()} on this machine "
                         f"({os.cpu_count() or 1} CPUs; a case uses one)")


def _worker_plugin_base():
    from distributed.diagnostics.plugin import WorkerPlugin

    return WorkerPlugin


class IgnoreInterrupt(_worker_plugin_base()):
    """A dask worker plugin: the worker ignores SIGINT. A terminal's Ctrl-C reaches every process of
    its group, and a local worker would end in a KeyboardInterrupt traceback on stderr; the client
    alone handles the interrupt (it cancels the cases and closes the cluster). Registered for the
    workers a nanny starts again after a death (those that start with the cluster inherit the
    ignored signal from :func:`_start_forkserver`). For the campaign's own local cluster only: the
    workers of a given scheduler are someone else's, stopped with Ctrl-C."""

    name = "activebelt-ignore-sigint"

    def setup(self, worker) -> None:
        import signal

        if threading.current_thread() is threading.main_thread():
            signal.signal(signal.SIGINT, signal.SIG_IGN)


def _start_forkserver() -> None:
    """Start multiprocessing's forkserver with SIGINT ignored: an ignored signal stays ignored through
    exec, a new Python keeps it so, and every worker forked from that server inherits it. Only this
    start (a fraction of a second) needs the signal ignored, not the cluster's start of a few
    seconds: an interrupt during those is the client's, as any later one. Only the main thread can
    change a handler: elsewhere the server starts as it is."""
    import multiprocessing.forkserver
    import signal

    if threading.current_thread() is not threading.main_thread():
        multiprocessing.forkserver.ensure_running()
        return
    old = signal.signal(signal.SIGINT, signal.SIG_IGN)
    try:
        multiprocessing.forkserver.ensure_running()
    finally:
        signal.signal(signal.SIGINT, old)


def _silence_worker_logs() -> None:
    """In a worker: only critical log records from dask from now on."""
    logging.getLogger("distributed").setLevel(logging.CRITICAL)


def _quiet_workers(client) -> None:
    """Before an interrupted campaign closes its own cluster: the workers stop logging errors, so the
    shutdown's races (a worker's heartbeat to a scheduler already closing) print no traceback."""
    try:
        client.run(_silence_worker_logs, wait=True)
    except Exception:  # noqa: BLE001 (a worker already gone: nothing left to silence)
        pass


@contextlib.contextmanager
def _held_interrupts():
    """Hold an interrupt while the block runs: yields a list that holds the signals that came. A
    LocalCluster interrupted in its constructor cannot be closed (dask asserts on its half-started
    workers at exit), one that is up can: the caller raises once it can close it. The workers do not
    see the interrupt (:func:`_start_forkserver`)."""
    import signal

    seen: list[int] = []
    if threading.current_thread() is not threading.main_thread():
        yield seen
        return
    old = signal.signal(signal.SIGINT, lambda signum, frame: seen.append(signum))
    try:
        yield seen
    finally:
        signal.signal(signal.SIGINT, old)


@contextlib.contextmanager
def connect(workers: int | None, scheduler: str | None, quiet: bool = False):
    """``(client, where)``: a new LocalCluster of ``workers`` processes (one thread each), or a client of
    the existing ``scheduler``. InputError (one line) if the scheduler cannot be reached, has no
    worker after :data:`WORKER_WAIT_S` or the local cluster has not started after
    :data:`CLUSTER_START_S`."""
    import dask
    from dask.distributed import Client, LocalCluster

    if scheduler is not None:
        probe_scheduler(scheduler)
        try:
            client = Client(scheduler, timeout=f"{CONNECT_TIMEOUT_S}s")
        except (OSError, TimeoutError, ValueError) as exc:
            raise InputError(
                f"cannot reach the dask scheduler at {scheduler}: {_one_line(str(exc))}"
            ) from None
        try:
            try:
                client.wait_for_workers(1, timeout=WORKER_WAIT_S)
            except (TimeoutError, OSError):
                raise InputError(
                    f"the dask scheduler at {scheduler} has no worker after {WORKER_WAIT_S} s"
                ) from None
            yield client, scheduler
        finally:
            client.close()
        return
    check_workers(workers)
    if not quiet:
        print(f"activebelt: starting a local dask cluster of {workers} worker processes "
              f"(at most {CLUSTER_START_S} s) ...", file=sys.stderr, flush=True)
    # the settings are read when the servers are made (a nanny keeps them for a worker it restarts)
    try:
        _start_forkserver()
        with dask.config.set(LOCAL_CLUSTER_CONFIG), _held_interrupts() as held:
            cluster = LocalCluster(
                n_workers=workers,
                threads_per_worker=1,
                processes=True,
                host="127.0.0.1",
                # a free port: dask's default 8787, when taken, prints a 4-line warning
                dashboard_address="127.0.0.1:0",
                silence_logs=logging.ERROR,
                timeout=f"{CLUSTER_START_S}s",
            )
    except (TimeoutError, OSError, RuntimeError) as exc:  # RuntimeError: "Nanny failed to start"
        raise InputError(f"the local dask cluster of {workers} workers did not start: "
                         f"{_one_line(str(exc)) or f'not within {CLUSTER_START_S} s'}") from None
    try:
        if held:  # Ctrl-C while the cluster started: stop now that it can be closed
            raise KeyboardInterrupt
        client = Client(cluster)
        try:
            client.register_plugin(IgnoreInterrupt())
            yield client, f"LocalCluster({workers} workers)"
        except KeyboardInterrupt:
            _quiet_workers(client)
            raise
        finally:
            client.close()
    finally:
        cluster.close()


def record_of(case: Case, result: dict, version: str) -> dict:
    """The stored record of ``case`` from its task's ``result``."""
    r = dict(result)
    if r.get("code_version") not in (None, version):
        r.update(
            status="failed",
            error=f"the worker runs code version {r['code_version']}, the campaign "
            f"{version}: install the same code on every worker",
        )
    return {
        "key": case.key,
        "argv": list(case.argv),
        "factors": case.factors,
        "code_version": version,
        **{k: r.get(k) for k in ("status", "error", "summary", "extra", "wall_s", "worker")},
    }


def run_cases(client, todo: list[Case], store: Store, post=None, counts: dict | None = None,
              quiet: bool = False) -> dict:
    """Run the (unique-key) cases ``todo`` on ``client``; store each record as it completes.

    Returns ``counts``, ``{"ok": n, "failed": n}`` of the cases run now (filled as they complete, so
    a caller that passes its dict keeps them after an interrupt). KeyboardInterrupt cancels what is
    left (what has finished is stored) and is re-raised. The progress (cases done, failures, time
    left) goes to stderr unless ``quiet`` (``activebelt.campaign.progress``).
    """
    from dask.distributed import as_completed

    from activebelt.campaign.progress import progress

    version = code_version()
    counts = {"ok": 0, "failed": 0} if counts is None else counts
    counts.setdefault("ok", 0)
    counts.setdefault("failed", 0)
    if not todo:
        return counts
    client.run(warm_up)
    by_key = {f"case-{c.key}": c for c in todo}
    futures = client.map(
        run_case,
        [c.run for c in todo],
        [c.inputs for c in todo],
        [store.run_dir(c.key) for c in todo],
        post=post,
        key=list(by_key),
        pure=False,
    )
    with progress(len(todo), desc="cases", unit="case", quiet=quiet) as bar:
        try:
            for fut in as_completed(futures):
                case = by_key[fut.key]
                try:
                    result = fut.result()
                except Exception as exc:  # the task itself failed (e.g. KilledWorker after repeated deaths)
                    result = {"status": "failed", "error": _error_text(exc)}
                record = record_of(case, result, version)
                store.put(record)
                counts[record["status"]] += 1
                bar.set_postfix(failed=counts["failed"], refresh=False)
                bar.update(1)
                fut.release()
        except KeyboardInterrupt:
            client.cancel(futures)
            raise
    return counts
