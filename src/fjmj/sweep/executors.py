"""Where a sweep's runs execute: this process, a spawn process pool, or Ray tasks.

Every executor calls the same `run_one` (load the variant, `Scenario.simulate`, `metrics.of_run`)
and hands each row to ``on_row`` as it arrives, in whatever order runs finish; a run's row
depends only on its `RunJob`, so executors and job counts give the same rows.

Statuses of a row: the runner's (completed, constraint_violated, diverged), plus ``invalid``
(the loader rejected this variant, e.g. a drawn mass below 0; the message is its error),
``error`` (an exception while running; the message names it) and ``failed`` (the process
running it died 3 times: once, and on both retries).
"""

from __future__ import annotations

import dataclasses
import logging
import os
import signal
import socket
from collections import deque
from collections.abc import Callable
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
from concurrent.futures.process import BrokenProcessPool

from fjmj.errors import UserError
from fjmj.interrupts import held
from fjmj.metrics import MARGIN_NAMES
from fjmj.sweep.spec import RunJob, SweepError, value_columns

EXECUTORS = ("local", "ray")
#: Retries of a run whose worker died (a run fails after 1 + RETRIES deaths).
RETRIES = 2
#: Seconds to wait for a TCP connection to a Ray address before giving up.
CONNECT_TIMEOUT = 2.0
#: Seconds a Ray address gets to answer as a Ray cluster (``ray.init`` waits far longer, more
#: than 120 s, on a port where something else listens).
RAY_JOIN_TIMEOUT = 30.0
#: Statuses a sweep adds to the runner's.
INVALID, ERROR, FAILED = "invalid", "error", "failed"


def metric_columns() -> list[str]:
    """The metric columns of a row, in `Metrics` order, min_margin as four columns (the
    names of `fjmj.bench.flat_row`); without status, which a row has once, up front."""
    from fjmj.metrics import Metrics

    out = []
    for f in dataclasses.fields(Metrics):
        if f.name == "min_margin":
            out += [f"min_margin_{name}" for name in MARGIN_NAMES]
        elif f.name != "status":
            out.append(f.name)
    return out


def make_row(job: RunJob, *, status: str, message: str, steps: int = 0,
             seed: int | None = None, metrics: dict | None = None) -> dict:
    """One row: run, variant, controller, the swept values, run.seed, status, message,
    steps (control steps simulated), every metric (None where missing), then the versions
    that ran it (``fjmj_version``, ``mujoco_version``, …; a Ray worker's own)."""
    from fjmj.deps import versions

    row = {"run": job.index, "variant": job.variant, "controller": job.controller}
    if job.scenario is not None:
        row.update(scenario=job.scenario, episode=job.variant)
    for key, value in job.values.items():
        row.update(value_columns(key, value))
    if "run.seed" not in row:
        row["run.seed"] = seed if seed is not None else job.run_seed
    row.update(status=status, message=message, steps=steps)
    metrics = metrics or {}
    for col in metric_columns():
        if col.startswith("min_margin_") and "min_margin" in metrics:
            row[col] = metrics["min_margin"][MARGIN_NAMES.index(col.removeprefix("min_margin_"))]
        else:
            row[col] = metrics.get(col)
    for name, version in versions().items():
        row[f"{name.replace('-', '_')}_version"] = version
    return row


def load(job: RunJob):
    """The job's `Scenario`, from the text the main process read (workers on other machines
    need not see the file)."""
    from fjmj.scenario import loads

    return loads(job.text, file=job.file, overrides=job.overrides, controller=job.table,
                 plugin=job.plugin)


def _kill_once(marker: str) -> None:
    """Test hook: SIGKILL this worker unless `marker` exists (creating it first); an empty
    `marker` kills it every time."""
    if not marker:
        os.kill(os.getpid(), signal.SIGKILL)
    try:
        fd = os.open(marker, os.O_CREAT | os.O_EXCL | os.O_WRONLY)
    except FileExistsError:
        return
    os.close(fd)
    os.kill(os.getpid(), signal.SIGKILL)


def run_one(job: RunJob, *, hooks: bool = True) -> dict:
    """Run one job and return its row (never raises for a run's own failure).

    Args:
        job: the run.
        hooks: honour `RunJob.kill_marker` (False when running in the main process).

    Raises:
        KeyboardInterrupt: when the run was interrupted (it has no row then).
    """
    from fjmj import pipeline

    if hooks and job.kill_marker is not None:
        _kill_once(job.kill_marker)
    try:
        scen = load(job)
    except UserError as exc:
        return make_row(job, status=INVALID, message=str(exc))
    try:
        finished = pipeline.run(scen, job.out, outputs=("mcap", "rrd") if job.record else (),
                                trace=job.trace, finish_interrupted=False)
        result, met = finished.result, finished.metrics.as_dict()
    except Exception as exc:  # a sampled variant that breaks a law is a row, not a crash
        text = " ".join(str(exc).split())
        return make_row(job, status=ERROR, message=f"{type(exc).__name__}: {text}",
                        seed=scen.run.seed)
    if job.table is None and job.plugin is None:
        job = dataclasses.replace(job, controller=scen.controller_kind)
    row = make_row(job, status=met["status"], message=result.message,
                   steps=result.n_samples, seed=scen.run.seed, metrics=met)
    row["engine"] = result.engine
    return row


def failed_row(job: RunJob, why: str) -> dict:
    """The row of a run whose worker died on every attempt."""
    return make_row(job, status=FAILED,
                    message=f"the worker running it died {1 + RETRIES} times ({why})")


def execute(jobs: list[RunJob], *, executor: str = "local", workers: int = 1,
            address: str | None = None, on_row: Callable[[dict], None],
            pool: LocalPool | None = None) -> None:
    """Run `jobs`, calling `on_row(row)` for each as it arrives.

    Args:
        jobs: the runs (any order; rows may arrive in any order).
        executor: "local" or "ray".
        workers: processes (local) or CPUs of a local Ray; 1 with local runs here, no pool.
        address: a Ray cluster to join (ray only).
        on_row: called in this process for each row.
        pool: a `LocalPool` to run in (local, workers > 1): its processes, their imports and
            compiled loops are kept for the next call (`fjmj tune` calls once per trial).

    Raises:
        SweepError: a bad executor, or a Ray that is missing or does not answer.
        KeyboardInterrupt: passed on after the workers are stopped.
    """
    preflight(executor, address)
    if executor == "ray":
        run_ray(jobs, workers=workers, address=address, on_row=on_row)
    elif workers <= 1:
        for job in jobs:
            on_row(run_one(job, hooks=False))
    elif pool is not None:
        run_local(jobs, workers=workers, on_row=on_row, pool=pool)
    else:
        with LocalPool(workers) as own:
            run_local(jobs, workers=workers, on_row=on_row, pool=own)


def available_cores() -> int:
    """The CPUs this process may run on."""
    try:
        return len(os.sched_getaffinity(0))
    except (AttributeError, OSError):
        return os.cpu_count() or 1


def capped_jobs(jobs: int, *, oversubscribe: bool = False, executor: str = "local",
                address: str | None = None) -> tuple[int, str]:
    """(the processes to start, a note: "" when `jobs` stands): at most the cores here, for a
    local pool or a local Ray (each process is an interpreter of about 170 MB), unless
    `oversubscribe`; a Ray cluster at `address` brings its own CPUs."""
    cores = available_cores()
    if oversubscribe or jobs <= cores or (executor == "ray" and address is not None):
        return jobs, ""
    return cores, (f"--jobs {jobs}: capped at the {cores} cores available (--oversubscribe "
                   "starts them all)")


def preflight(executor: str, address: str | None) -> None:
    """Check the executor before anything runs (before ``--out`` is touched): its name, Ray
    installed, and for an address that it answers as a Ray cluster, by joining it (`join_ray`;
    `run_ray` then uses that connection).

    Raises:
        SweepError: one line saying what is wrong.
    """
    if executor not in EXECUTORS:
        raise SweepError(f"--executor: expected one of {', '.join(EXECUTORS)}, got {executor!r}")
    if address is not None and executor != "ray":
        raise SweepError("--address: only with --executor ray")
    if executor == "ray":
        _import_ray()
        if address is not None:
            check_address(address)
            join_ray(address)


def _import_ray():
    try:
        import ray
    except ImportError:
        raise SweepError("--executor ray needs `pip install fjmj[ray]`") from None
    return ray


# --- local processes -------------------------------------------------------------------------

def _init_worker(parent: int) -> None:
    """Pool workers leave Ctrl-C to the main process, which stops them, and die with it
    (even when it is killed by SIGKILL)."""
    from fjmj.interrupts import die_with_parent

    signal.signal(signal.SIGINT, signal.SIG_IGN)
    die_with_parent(parent)


def _pool_run(job: RunJob) -> dict:
    return run_one(job, hooks=True)


#: A -W option for the processes multiprocessing starts: its resource tracker (a process of
#: its own) warns of the semaphores of a pool that was stopped at once (Ctrl-C, SIGTERM) as it
#: removes them, which is its job; two warnings of 2 lines each after the one-line report.
_QUIET_TRACKER = "ignore::UserWarning:multiprocessing.resource_tracker"


def _new_pool(workers: int) -> ProcessPoolExecutor:
    import multiprocessing as mp
    import sys

    if _QUIET_TRACKER not in sys.warnoptions:  # read when the tracker starts, with the pool
        sys.warnoptions.append(_QUIET_TRACKER)
    return ProcessPoolExecutor(max_workers=workers, mp_context=mp.get_context("spawn"),
                               initializer=_init_worker, initargs=(os.getpid(),))


def _stop(pool: ProcessPoolExecutor) -> None:
    """Cancel what is queued and end the workers now."""
    procs = list((getattr(pool, "_processes", None) or {}).values())
    pool.shutdown(wait=False, cancel_futures=True)
    for proc in procs:
        if proc.is_alive():
            proc.terminate()
    for proc in procs:
        proc.join(timeout=5)


class LocalPool:
    """A spawn `ProcessPoolExecutor` of `workers` processes that outlives one `run_local`
    (a context manager: the processes end when it closes, or at once on an error)."""

    def __init__(self, workers: int) -> None:
        self.workers = workers
        self.executor = _new_pool(workers)

    def renew(self) -> ProcessPoolExecutor:
        """A fresh executor in place of a broken one (its processes are gone)."""
        self.executor.shutdown(wait=True)
        self.executor = _new_pool(self.workers)
        return self.executor

    def __enter__(self) -> LocalPool:
        return self

    def __exit__(self, kind, value, tb) -> None:
        if kind is None:
            self.executor.shutdown(wait=True)
        else:
            _stop(self.executor)


def run_local(jobs: list[RunJob], *, workers: int, on_row: Callable[[dict], None],
              pool: LocalPool) -> None:
    """`jobs` in the processes of `pool`.

    At most `workers` runs are in flight. When a worker dies, the pool breaks and every run
    in flight is charged one failed attempt and queued again; a fresh pool then runs each
    run that has failed before alone, so a run that kills its worker is charged exactly and
    the runs beside it are not. A run that fails 1 + RETRIES times gets a "failed" row.
    """
    todo = deque(jobs)
    attempts: dict[int, int] = {}
    inflight: dict = {}
    executor = pool.executor
    try:
        while todo or inflight:
            while todo and len(inflight) < workers:
                alone = attempts.get(todo[0].index, 0) > 0
                if alone and inflight:
                    break
                job = todo.popleft()
                with held():  # a submit may start a worker: never cut in two
                    inflight[executor.submit(_pool_run, job)] = job
                if alone:
                    break
            done, _ = wait(inflight, return_when=FIRST_COMPLETED)
            broken = None
            while done:
                for fut in done:
                    job = inflight.pop(fut)
                    try:
                        row = fut.result()
                    except BrokenProcessPool as exc:
                        broken = exc
                        attempts[job.index] = attempts.get(job.index, 0) + 1
                        if attempts[job.index] > RETRIES:
                            on_row(failed_row(job, f"{type(exc).__name__}: {exc}"))
                        else:
                            todo.appendleft(job)
                        continue
                    on_row(row)
                # a broken pool fails every run in flight: collect them all before rebuilding
                done = wait(inflight)[0] if broken is not None and inflight else set()
            if broken is not None:
                todo = deque(sorted(todo, key=lambda j: j.index))
                executor = pool.renew()
    except BaseException:
        _stop(pool.executor)
        raise


# --- Ray -------------------------------------------------------------------------------------

def check_address(address: str) -> None:
    """Raise `SweepError` unless the address's host:port accepts a TCP connection and answers
    as a gRPC server within CONNECT_TIMEOUT each (``ray.init`` can hang on a dead address, or
    on one where something else listens), and, for ray://, the Ray client is installed."""
    if address in ("auto", "local"):
        return
    target = address.removeprefix("ray://")
    host, sep, port = target.rpartition(":")
    host = host.strip("[]")
    if not sep or not host or not port.isdigit():
        raise SweepError(f"--address {address!r}: expected HOST:PORT, ray://HOST:PORT or auto")
    if address.startswith("ray://"):
        from ray._private.utils import get_ray_client_dependency_error

        if get_ray_client_dependency_error() is not None:
            raise SweepError(f"--address {address}: a ray:// address needs the Ray client "
                             "(`pip install 'ray[client]'`); or give the cluster's GCS "
                             "address HOST:PORT")
    try:
        conn = socket.create_connection((host, int(port)), timeout=CONNECT_TIMEOUT)
    except OSError as exc:
        why = exc.strerror or type(exc).__name__
        raise SweepError(f"--address {address}: nothing answers at {host}:{port} ({why}); "
                         "start a cluster with `ray start --head`, or leave out --address "
                         "for a local one") from None
    with conn:
        if not _speaks_grpc(conn):
            raise SweepError(f"--address {address}: {host}:{port} answers, but not as a Ray "
                             "cluster (no gRPC there); give the head node's GCS port (ray "
                             "start prints it, 6379 by default) or its ray:// client port")


#: An HTTP/2 client's connection preface and an empty SETTINGS frame (RFC 9113, 3.4 and 6.5).
_H2_PREFACE = b"PRI * HTTP/2.0\r\n\r\nSM\r\n\r\n" + b"\x00\x00\x00\x04\x00\x00\x00\x00\x00"


def _speaks_grpc(conn: socket.socket) -> bool:
    """Whether the server on `conn` answers an HTTP/2 preface with a SETTINGS frame, as every
    gRPC server (Ray's GCS and its client server) does first."""
    try:
        conn.settimeout(CONNECT_TIMEOUT)
        conn.sendall(_H2_PREFACE)
        head = b""
        while len(head) < 9:
            part = conn.recv(9 - len(head))
            if not part:
                return False
            head += part
    except OSError:
        return False
    return head[3] == 0x04 and head[4] & 0x01 == 0  # a SETTINGS frame, not its ACK


def _session_dir(ray) -> str | None:
    """The session folder of the local Ray cluster this process started (None if unknown)."""
    node = getattr(getattr(ray, "_private", None), "worker", None)
    node = getattr(node, "_global_node", None)
    try:
        return str(node.get_session_dir_path()) if node is not None else None
    except Exception:  # a Ray without it: no reaper
        return None


def _reap_when_gone(session_dir: str | None) -> int | None:
    """Fork a process that outlives this one and, once this one is gone (its pipe closes: at
    the end of `run_ray`, or when this process dies, even by SIGKILL), kills every process
    that holds a file of `session_dir` open: what is left of the local Ray cluster. Ray's
    agents otherwise outlive a killed sweep by minutes, and cannot be told to die with it
    (the raylet starts them). Returns the pipe's write end (None: no session folder)."""
    if not session_dir:
        return None
    read, write = os.pipe()
    parent = os.getpid()
    pid = os.fork()
    if pid:
        os.close(read)
        return write
    try:  # the reaper: only os calls, no lock another thread could hold
        signal.signal(signal.SIGINT, signal.SIG_IGN)
        signal.signal(signal.SIGTERM, signal.SIG_IGN)
        os.closerange(3, read)
        os.closerange(read + 1, 1 << 16)
        while os.read(read, 1):
            pass
        _kill_holders(session_dir, spare=parent)  # the sweep itself, if it ended normally
    finally:
        os._exit(0)


def _kill_holders(folder: str, *, spare: int) -> None:
    """SIGKILL every process but this one and `spare` with a file under `folder` open (from
    /proc)."""
    prefix = folder.rstrip("/") + "/"
    mine = {os.getpid(), spare}
    for entry in os.listdir("/proc"):
        if not entry.isdigit() or int(entry) in mine:
            continue
        try:
            fds = os.listdir(f"/proc/{entry}/fd")
        except OSError:
            continue
        for fd in fds:
            try:
                target = os.readlink(f"/proc/{entry}/fd/{fd}")
            except OSError:
                continue
            if target.startswith(prefix):
                try:
                    os.kill(int(entry), signal.SIGKILL)
                except OSError:
                    pass
                break


class _Without(logging.Filter):
    """Drops the log records whose message contains `text`."""

    def __init__(self, text: str) -> None:
        super().__init__()
        self.text = text

    def filter(self, record: logging.LogRecord) -> bool:
        return self.text not in record.getMessage()


#: The address `join_ray` joined (this process's Ray connection, which `run_ray` ends).
_joined: str | None = None


def join_ray(address: str) -> None:
    """Join the Ray cluster at `address` now, within RAY_JOIN_TIMEOUT s.

    Raises:
        SweepError: it did not answer in time, or refused (authentication, a version
            mismatch): one line with Ray's first.
    """
    global _joined
    import threading

    ray = _import_ray()
    if ray.is_initialized():
        return
    os.environ.setdefault("RAY_USAGE_STATS_ENABLED", "0")
    box: dict = {}

    def init() -> None:
        try:
            ray.init(address=address, logging_level=logging.WARNING, log_to_driver=False)
        except BaseException as exc:
            box["error"] = exc

    # Joined from a thread, so that a cluster that never answers cannot hold the sweep; Ray
    # then leaves SIGTERM to fjmj (which ends a sweep or bench itself) and says so: not said.
    worker_log = logging.getLogger("ray._private.worker")
    quiet = _Without("SIGTERM handler is not set")
    worker_log.addFilter(quiet)
    thread = threading.Thread(target=init, name="fjmj-ray-join", daemon=True)
    thread.start()
    thread.join(RAY_JOIN_TIMEOUT)
    worker_log.removeFilter(quiet)
    if thread.is_alive():
        raise SweepError(f"--address {address}: no Ray cluster answered within "
                         f"{RAY_JOIN_TIMEOUT:g} s")
    if "error" in box:
        exc = box["error"]
        first = (str(exc).strip().splitlines() or [""])[0]
        raise SweepError(f"--address {address}: Ray could not join it ({type(exc).__name__}: "
                         f"{first[:160]})")
    _joined = address


def _ray_run(job: RunJob) -> dict:
    return run_one(job, hooks=True)


def run_ray(jobs: list[RunJob], *, workers: int, address: str | None,
            on_row: Callable[[dict], None]) -> None:
    """`jobs` as Ray tasks (``max_retries=RETRIES``: Ray reruns a task whose worker died).

    Joins the cluster at `address`, or starts a local one with `workers` CPUs, unless Ray is
    already initialised in this process (then it is used and left running).
    """
    global _joined
    ray = _import_ray()  # the address was checked (and joined) by `preflight`
    own = not ray.is_initialized() or (address is not None and _joined == address)
    if own and not ray.is_initialized():
        os.environ.setdefault("RAY_USAGE_STATS_ENABLED", "0")
        quiet = {"logging_level": logging.WARNING, "log_to_driver": False}
        if address is not None:
            ray.init(address=address, **quiet)
        else:
            ray.init(num_cpus=workers, include_dashboard=False, **quiet)
    reaper = _reap_when_gone(_session_dir(ray)) if own and address is None else None
    task = ray.remote(max_retries=RETRIES)(_ray_run)
    window = max(2, 2 * int(ray.cluster_resources().get("CPU", workers)))
    todo = deque(jobs)
    refs: dict = {}
    try:
        while todo or refs:
            while todo and len(refs) < window:
                job = todo.popleft()
                refs[task.remote(job)] = job
            done, _ = ray.wait(list(refs), num_returns=1)
            for ref in done:
                job = refs.pop(ref)
                try:
                    row = ray.get(ref)
                except ray.exceptions.RayTaskError:
                    raise  # run_one raised: a bug, as in the local executor
                except ray.exceptions.RayError as exc:
                    first = (str(exc).strip().splitlines() or [""])[0]
                    row = failed_row(job, f"Ray: {type(exc).__name__}: {first}")
                on_row(row)
    except BaseException:
        for ref in refs:
            ray.cancel(ref, force=True)
        raise
    finally:
        if own:
            ray.shutdown()
            _joined = None
        if reaper is not None:
            os.close(reaper)  # the reaper kills what is left of the local cluster, and ends
