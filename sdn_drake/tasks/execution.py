"""Where a pipeline's jobs run: spawned processes on this machine (the default), or Ray tasks.

Training restarts, closed-loop evaluations, identification fits and sweep runs are jobs: pure
functions of their (seeded) arguments, so the executor decides where and how fast they run,
never what they compute. Every pipeline config holds one :class:`ExecutionConfig`
(``execution:`` in its YAML; ``--executor``, ``--ray-address`` and ``--workers`` on the command
line), and every stage runs its jobs through :func:`run_jobs` (identify runs them with
:func:`run_in_process` when it has one local worker: no worker's start-up for small problems).

Ray is an optional extra (``pip install sdn-drake[ray]``); nothing here imports it unless a
config asks for the Ray executor.
"""

import contextlib
import contextvars
import functools
import importlib.util
import logging
import multiprocessing
import os
import pickle
import signal
import threading
import time
from concurrent.futures import ProcessPoolExecutor
from concurrent.futures.process import BrokenProcessPool
from dataclasses import dataclass, field
from typing import Callable, Iterable

from tqdm import tqdm

from sdn_drake.checks import Checked, at_least, one_of

EXECUTORS = ["local", "ray"]


def call(function: Callable, *args):
    """``function(*args)``: the job function of a :func:`run_jobs` call whose jobs run
    different functions (each job is ``(function, *args)``)."""
    return function(*args)


def default_workers() -> int:
    return max(1, min(2, os.cpu_count() or 1))


@dataclass
class ExecutionConfig(Checked):
    """How jobs run; never changes a number.

    ``executor``: "local" (``workers`` spawned processes on this machine) or "ray" (one Ray
    task per job, one CPU each). With "ray" and no ``ray_address``, each stage starts a
    private Ray instance of ``workers`` CPUs on this machine and stops it afterwards; with
    ``ray_address`` (``host:port``, or "auto" for the cluster started on this machine with
    ``ray start``) it runs on that cluster, as many jobs at once as the cluster has CPUs, and
    leaves the cluster running. Every node must have the same sdn-drake installed, and reach
    the output folder at the same path (a shared file system beyond one machine): jobs read
    their inputs and write checkpoints there.
    """

    executor: str = "local"
    workers: int = field(default_factory=default_workers)
    ray_address: str | None = None

    def validate(self):
        one_of(self, "executor", EXECUTORS)
        at_least(self, 1, "workers")
        if self.ray_address is not None:
            if self.executor != "ray":
                raise ValueError(f"ray_address {self.ray_address!r} is only used with "
                                 f"executor 'ray' (--executor ray), not {self.executor!r}")
            if not self.ray_address.strip():
                raise ValueError("ray_address must be host:port or 'auto', got ''")
        if self.executor == "ray" and importlib.util.find_spec("ray") is None:
            raise ValueError("executor 'ray' (--executor ray) needs `pip install "
                             "sdn-drake[ray]`: ray is not installed")


def run_jobs(function: Callable, jobs: Iterable[tuple], execution: ExecutionConfig,
             progress: str | None = None, unit: str = "job"):
    """Yields ``function(*job)`` for every job, in the order of ``jobs``, computed as
    ``execution`` says (one torch thread per job).

    ``function`` must pickle: a module-level function (sent to other processes by name), or
    a picklable callable such as a :class:`~sdn_drake.tasks.run.TrainingJob` or a bound method
    of a picklable object (a :class:`~sdn_drake.models.selection.FitProblem`'s fits). On
    any exception in a job, KeyboardInterrupt or SystemExit (or the CLI's ``Interrupted``), the
    jobs not yet finished are cancelled and their processes ended before the exception
    propagates, so that a stopped pipeline leaves no process behind.
    """
    backend = _ray_jobs if execution.executor == "ray" else _local_jobs
    return backend(function, list(jobs), execution, progress, unit)


def run_in_process(function: Callable, jobs: Iterable[tuple], progress: str | None = None,
                   unit: str = "job"):
    """Yields ``function(*job)`` for every job, in order, computed in this process with one
    torch thread per job as a worker has (no worker's start-up cost: small problems). Torch's
    default of a thread per core made each small fit's steps several times slower on a busy
    machine; this process's thread count is restored after each job."""
    import torch
    for job in tqdm(list(jobs), desc=progress, disable=progress is None, unit=unit):
        threads = torch.get_num_threads()
        torch.set_num_threads(1)
        try:
            result = function(*job)
        finally:
            torch.set_num_threads(threads)
        yield result


# ----------------------------------------------------------------------- local processes
def _exit_with_parent(parent: int):
    while True:
        time.sleep(1.0)
        if os.getppid() != parent:
            os._exit(1)


def _init_worker(parent: int):
    """One torch thread per worker, and an exit as soon as the parent process ``parent`` is
    gone (after a SIGKILL, say, even one before this worker finished starting), so that no
    worker outlives the command.

    A worker's progress bars (tqdm's, hidden or not) share a thread lock: tqdm's default also
    makes a multiprocessing lock, a named semaphore that a worker ended by a stopped command
    never releases, so that Python's resource tracker warned of it after the clean message."""
    import torch  # workers train with one thread each; the parent may never need torch
    torch.set_num_threads(1)
    tqdm.set_lock(threading.RLock())
    threading.Thread(target=_exit_with_parent, args=(parent,), daemon=True).start()


def _in_order(futures, progress, unit):
    """The futures in job order, with a progress bar that counts them as they finish (a long
    first job does not hold the bar at 0 while the others complete)."""
    bar = tqdm(total=len(futures), desc=progress, disable=progress is None, unit=unit)
    for future in futures:
        future.add_done_callback(lambda _: bar.update())
    try:
        yield from futures
    finally:
        bar.close()


_WORKER_DIED = (
    "a worker process ended before finishing its job (its error, if any, is printed above; "
    "or it ran out of memory). Worker processes import the Python script that started them "
    "again, so a script's top-level sdn-drake calls must sit under "
    "`if __name__ == \"__main__\":` (Python's multiprocessing rule)")
_IMPORTED_BY_WORKER = (
    "a worker process, importing the script that started it, reached sdn-drake's jobs again: "
    "put the script's top-level sdn-drake calls under `if __name__ == \"__main__\":` "
    "(Python's multiprocessing rule)")


_SHARED_POOL: contextvars.ContextVar = contextvars.ContextVar("sdn_drake_worker_pool",
                                                             default=None)


def _start_resource_tracker():
    """Starts multiprocessing's resource tracker (if it is not running) with SIGHUP ignored.
    It ignores SIGINT and SIGTERM itself but not SIGHUP: a hang-up of the process group
    killed it, and the tracker relaunched in its place printed a KeyError traceback for every
    semaphore the pool then released. An ignored signal stays ignored across the exec."""
    if threading.current_thread() is not threading.main_thread():
        return                                   # (signal handlers: main thread only)
    from multiprocessing import resource_tracker
    previous = signal.signal(signal.SIGHUP, signal.SIG_IGN)
    try:
        resource_tracker.ensure_running()
    finally:
        signal.signal(signal.SIGHUP, previous)


def _new_pool(execution: ExecutionConfig) -> ProcessPoolExecutor:
    # A worker importing an unguarded script would run the script's sdn-drake calls again:
    # stop there (Python's own check in multiprocessing reads the same private flag).
    if getattr(multiprocessing.current_process(), "_inheriting", False):
        raise RuntimeError(_IMPORTED_BY_WORKER)
    _start_resource_tracker()
    return ProcessPoolExecutor(max_workers=execution.workers,
                               mp_context=multiprocessing.get_context("spawn"),
                               initializer=_init_worker, initargs=(os.getpid(),))


def _end(pool: ProcessPoolExecutor):
    """Ends a pool at once: its processes terminated, its queued jobs cancelled."""
    for process in list((getattr(pool, "_processes", None) or {}).values()):
        process.terminate()
    pool.shutdown(wait=False, cancel_futures=True)


@contextlib.contextmanager
def worker_pool(execution: ExecutionConfig):
    """Runs every :func:`run_jobs` call inside (with the same ``execution``) on one pool of
    local worker processes, started once, instead of one pool per call: a pipeline of many
    short stages (identify's K search) saves each worker's start (importing torch and
    Drake, a few seconds). Does nothing for the Ray executor. The pool ends with the block,
    at once on an exception."""
    if execution.executor != "local":
        yield
        return
    pool = _new_pool(execution)
    token = _SHARED_POOL.set((pool, execution.workers))
    try:
        yield
    except BaseException:
        _end(pool)
        raise
    finally:
        _SHARED_POOL.reset(token)
    pool.shutdown(wait=True)


def _local_jobs(function, jobs, execution, progress, unit):
    shared = _SHARED_POOL.get()
    pool = shared[0] if shared is not None and shared[1] == execution.workers \
        else _new_pool(execution)
    try:
        futures = [pool.submit(function, *job) for job in jobs]
        for future in _in_order(futures, progress, unit):
            yield future.result()
    except BaseException as err:
        _end(pool)
        if isinstance(err, BrokenProcessPool):
            raise BrokenProcessPool(_WORKER_DIED) from err
        raise
    if shared is None or pool is not shared[0]:
        pool.shutdown(wait=True)


# ------------------------------------------------------------------------------- Ray tasks
@functools.cache
def _setup_ray_worker():
    """A Ray worker is set up as a local one, its parent being its node's raylet: a worker
    busy in a job would otherwise go on after a SIGKILL took the raylet down with the
    driver that started it."""
    _init_worker(os.getppid())


def _ray_task(function, job: bytes) -> bytes:
    """One job in a Ray worker process, with one torch thread (as a local worker).

    The job and its result travel pickled, as they do to and from a local worker: Ray would
    otherwise hand NumPy arrays over read-only (zero-copy from its object store), and a job
    must see the same arguments whichever executor runs it."""
    _setup_ray_worker()
    return pickle.dumps(function(*pickle.loads(job)))


def _connect(ray, execution: ExecutionConfig):
    """Connects this process to the cluster at ``execution.ray_address``, or starts a private
    Ray instance of ``execution.workers`` CPUs (stopped by ``ray.shutdown()``).

    ``ray.init`` replaces SIGTERM's handler with one that calls ``sys.exit``; the handler that
    was there (the CLI's, which raises ``Interrupted``) is put back, so that SIGTERM unwinds a
    Ray stage as it does every other stage."""
    in_main_thread = threading.current_thread() is threading.main_thread()
    previous = signal.getsignal(signal.SIGTERM) if in_main_thread else None
    try:
        if execution.ray_address:
            ray.init(address=execution.ray_address, logging_level=logging.WARNING)
        else:
            ray.init(num_cpus=execution.workers, include_dashboard=False,
                     logging_level=logging.WARNING)
    finally:
        if in_main_thread:
            signal.signal(signal.SIGTERM, previous)


def _ray_jobs(function, jobs, execution, progress, unit):
    import ray  # the optional extra; ExecutionConfig.validate() said it is installed

    connected_here = not ray.is_initialized()
    if connected_here:
        _connect(ray, execution)
    refs = []
    try:
        # Named after the job function (or a callable job's class, such as TrainingJob).
        name = getattr(function, "__name__", type(function).__name__)
        task = ray.remote(num_cpus=1)(_ray_task).options(name=name)
        refs = [task.remote(function, pickle.dumps(job)) for job in jobs]
        # Waiting on futures, not in ray.get: a signal handler's exception (the CLI's
        # Interrupted) raised inside ray.get's own signal check comes out as a SystemError.
        futures = [ref.future() for ref in refs]
        for future in _in_order(futures, progress, unit):
            try:
                result = future.result()
            except ray.exceptions.RayTaskError as err:
                # The job's own exception, as from a local worker (the CLI reports its
                # errors by type), with Ray's remote traceback as its cause.
                raise err.cause from err
            yield pickle.loads(result)
    except BaseException:
        for ref in refs:
            ray.cancel(ref, force=True)
        raise
    finally:
        if connected_here:      # stops a private instance; only disconnects from a cluster
            ray.shutdown()
