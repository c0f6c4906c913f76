# SPDX-License-Identifier: GPL-2.0-or-later
"""Where the tiles run: in this process, in worker processes, or on a Dask cluster (cluster.py).

Tiles are independent once their seams are fixed, so every way gives the same
results; each result comes back to the caller (on_result) as its tile ends. A cancel
or a failed tile stops the others: the workers ask a shared flag as the engine asks
is_cancelled, and what is still queued is dropped. The writer's workers, which bind the
GeoPackage's rows (geopackage/parts.py), run here too, with their results in order (ordered_results).

A worker that ends without its result (killed: by the out-of-memory killer, by a user) ends the
run at once with WorkerLost, whatever stage it is in; no wait on the pool is left without a bound.
"""
import collections
import concurrent.futures
import contextlib
import ctypes
import itertools
import multiprocessing
import os
import signal
import sys
import sysconfig
import threading
import time
from concurrent.futures.process import BrokenProcessPool

from ..errors import Cancelled, InputError, OutputError

_POLL = 0.1  # seconds between looks at the tiles and at the caller's cancel
_PARENT_POLL = 0.5  # seconds between a worker's looks at whether its caller is still there
_GRACE = 10.0  # seconds the workers have to stop their tasks once told to, before they are killed
MAX_WORKERS = 1024  # processes a run may ask for; more is a typo (and overflows the pool's semaphores)
_WINDOWS_WORKERS = 61  # ProcessPoolExecutor's limit on Windows (WaitForMultipleObjects' 63, less its own 2)
_MEMORY_SHARE = 0.75  # of the memory available, what the workers may take together

LOST = "a worker process was lost (killed, out of memory?): nothing was written"


class WorkerLost(OutputError):
    """A worker process ended without its result (killed by the out-of-memory killer or by a user,
    crashed): the run stops, nothing is written and an existing output is kept."""

    def __init__(self, message=LOST):
        super().__init__(message)


def run_tasks(fn, tasks, *, workers=1, scheduler=None, is_cancelled=None, on_result=None, say=None):
    """fn(task, is_cancelled) for every task; on_result(result) here, as each ends (in any order).

    workers: processes on this machine (1: in this process; 0: one per core); scheduler: the
    address of a dask.distributed scheduler (then workers is ignored). say(message): what the
    user should read about the cluster (its workers lost)."""
    is_cancelled = is_cancelled or (lambda: False)
    on_result = on_result or (lambda result: None)
    if scheduler:
        from .cluster import on_cluster  # Dask is imported only for a cluster run
        return on_cluster(fn, tasks, scheduler, is_cancelled, on_result, say=say)
    workers = workers or os.cpu_count() or 1
    if workers == 1 or len(tasks) <= 1:
        for task in tasks:
            if is_cancelled():
                raise Cancelled()
            on_result(fn(task, is_cancelled))
        return
    _in_processes(fn, tasks, min(workers, len(tasks)), is_cancelled, on_result)


def check_workers(workers):
    if (isinstance(workers, bool) or not isinstance(workers, int) or workers < 0
            or workers > MAX_WORKERS):
        raise InputError(f"workers: expected 0 (one per core) or a whole number of processes up to {MAX_WORKERS}, "
                         f"got {workers!r}")
    return workers


def pool_size(workers, jobs, per_worker, what="jobs", say=None, have=None):
    """How many processes to start for `jobs` jobs each needing about `per_worker` bytes: `workers`
    (0: one per core), but no more than there are jobs, than the memory available (`have` bytes,
    None: unknown) holds and than the platform allows. A count asked for and lowered is said
    (say(message)), with why; one per core lowered too, but for the jobs alone."""
    asked = workers or os.cpu_count() or 1
    count, why, told = asked, [], bool(workers)
    if count > max(1, jobs):
        count = max(1, jobs)
        why.append(f"{jobs:,} {what} to share out")
    if have:
        fits = max(1, int(have * _MEMORY_SHARE // max(1, per_worker)))
        if count > fits:
            count, told = fits, True
            why.append(f"what memory holds: about {per_worker / 2**20:,.0f} MB each, {have / 1e9:.1f} GB available")
    if sys.platform == "win32" and count > _WINDOWS_WORKERS:
        count, told = _WINDOWS_WORKERS, True
        why.append(f"at most {_WINDOWS_WORKERS} on Windows")
    if say is not None and told and count < asked:
        said = str(workers) if workers else f"one per core ({asked})"
        say(f"Worker processes: {said} asked for, {count} started ({'; '.join(why)})")
    return count


# -- processes on this machine ---------------------------------------------------------------

class _StopFlag:
    """The flag that tells the workers' tasks to stop: a byte of shared memory, read and set without a
    lock. (A multiprocessing.Event takes a lock to be read: a worker killed while reading it would
    leave it held, and the caller's set() would then wait for ever.)"""

    def __init__(self, context):
        self._value = context.RawValue(ctypes.c_bool, False)

    def set(self):
        self._value.value = True

    def is_set(self):
        return bool(self._value.value)


_stop = None  # in a worker process: the shared cancel flag


def _start_worker(stop, parent):
    global _stop
    _stop = stop
    one_thread()
    # Ctrl-C reaches the whole process group: the caller answers it and sets the flag.
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    threading.Thread(target=_exit_with, args=(parent,), daemon=True, name="aht-parent-watch").start()


def one_thread():
    """In a worker process, of the pool or of a Dask cluster: the workers are the run's parallelism,
    so the engine's kernels (core/engine/compiled.py) measure on one thread."""
    os.environ["NUMBA_NUM_THREADS"] = "1"  # read when numba is imported
    numba = sys.modules.get("numba")
    if numba is not None:  # imported already (by an earlier task, or by another user of the worker)
        numba.set_num_threads(1)  # for this thread, the task's


def _exit_with(parent):
    """A worker whose caller is gone (killed: no cancel can reach it) ends too, within a second,
    instead of working on for nobody under pid 1."""
    while os.getppid() == parent:
        time.sleep(_PARENT_POLL)
    os._exit(1)


def _in_worker(fn, task):
    return fn(task, _stop.is_set)


_shared = None  # (pool, stop) while a shared_pool() block runs


@contextlib.contextmanager
def shared_pool(workers):
    """Within the block, the runs in processes here (run_tasks, ordered_results) share the same
    `workers` processes (0: one per core), started once: a tiled run's tiles, then its writer's parts.
    Each process then counts once in the memory of the run, not once per stage (Borneo, 2 workers:
    the peaks summed over the processes, 1.35-1.6 -> 1.16 GB)."""
    global _shared
    workers = workers or os.cpu_count() or 1
    if workers == 1 or _shared is not None:
        yield
        return
    with _process_pool(workers) as shared:
        _shared = shared
        try:
            yield
        finally:
            _shared = None


@contextlib.contextmanager
def _process_pool(workers):
    """(pool, stop): `workers` processes and the flag that tells their tasks to stop, set on the way
    out of the block by an exception (a cancel, a failed task, a closed generator). Inside a
    shared_pool() block, its processes, whatever `workers` is."""
    if _shared is not None:  # a failure here ends the run: the shared pool stops with it
        with _stopped_on_failure(*_shared):
            yield _shared
        return
    # Fresh interpreters (spawn), not forks of this process: a fork would inherit the caller's
    # memory (QGIS's included) and its threads.
    context = multiprocessing.get_context("spawn")
    context.set_executable(python_executable())
    stop = _StopFlag(context)
    pool = concurrent.futures.ProcessPoolExecutor(workers, mp_context=context, initializer=_start_worker,
                                                  initargs=(stop, os.getpid()))
    try:
        with _stopped_on_failure(pool, stop):
            yield pool, stop
    finally:
        pool.shutdown(wait=True)  # after a failure, already done: returns at once


@contextlib.contextmanager
def _stopped_on_failure(pool, stop):
    """On an exception out of the block: the tasks told to stop, the queued ones dropped, the pool
    shut down within a bound; a lost worker raised as WorkerLost (unless the run was cancelled, or
    is interrupted, or the block is a generator closed on another failure: that one stands)."""
    try:
        yield
    except BaseException as error:
        stop.set()
        lost = isinstance(error, (BrokenProcessPool, WorkerLost)) or _lost(pool)
        _shut_down(pool, lost)
        if lost and isinstance(error, Exception) and not isinstance(error, (WorkerLost, Cancelled)):
            raise WorkerLost() from None
        raise


def _lost(pool):
    """Whether a worker of `pool` ended without being asked to (the pool then calls itself broken)."""
    if getattr(pool, "_broken", False):
        return True
    try:
        processes = list((getattr(pool, "_processes", None) or {}).values())
        return not getattr(pool, "_shutdown_thread", False) and any(p.exitcode is not None for p in processes)
    except (RuntimeError, OSError, ValueError):  # changed under us by the pool's own thread
        return False


def _shut_down(pool, lost):
    """Shut `pool` down, its queued tasks dropped, waiting at most about 2 * _GRACE seconds.

    Python's pool (3.8-3.11: CPython gh-94777) can otherwise wait for ever after a lost worker: its
    thread that feeds the tasks to the workers is blocked writing a large one (an untiled level's
    rows) into a pipe no worker reads any more, and the pool's shutdown waits for that thread. The
    workers are killed and the pipe's reading end closed here, so that the write fails and the thread
    ends. The same is done to workers that do not stop their tasks within _GRACE seconds of a cancel."""
    thread = getattr(pool, "_executor_manager_thread", None)
    processes = list((getattr(pool, "_processes", None) or {}).values())
    calls = getattr(pool, "_call_queue", None)
    # cancel_futures, not each future's cancel(): Python 3.11's pool can miss the last wake-up
    # after futures cancelled one by one, and its shutdown then waits for ever.
    pool.shutdown(wait=False, cancel_futures=True)
    if thread is None:
        return
    if not lost:
        thread.join(_GRACE)
        if not thread.is_alive():
            return
    for process in processes:
        with contextlib.suppress(Exception):
            process.kill()
    reader = getattr(calls, "_reader", None)
    if reader is not None:
        with contextlib.suppress(Exception):
            reader.close()
    thread.join(_GRACE)


def _gone(is_cancelled):
    """What a lost worker means: the run's cancel when one was asked for (a SIGTERM to the whole
    process group ends the workers too), else WorkerLost."""
    return Cancelled() if is_cancelled() else WorkerLost()


def _in_processes(fn, tasks, workers, is_cancelled, on_result):
    with _process_pool(workers) as (pool, _):
        try:
            pending = {pool.submit(_in_worker, fn, task) for task in tasks}
            while pending:
                done, pending = concurrent.futures.wait(pending, timeout=_POLL,
                                                        return_when=concurrent.futures.FIRST_COMPLETED)
                for future in done:
                    on_result(future.result())
                if is_cancelled():
                    raise Cancelled()
                if not done and _lost(pool):
                    raise _gone(is_cancelled)
        except BrokenProcessPool:
            raise _gone(is_cancelled) from None


def ordered_results(fn, tasks, workers, is_cancelled=None, ahead=2):
    """fn(task, is_cancelled) for each task of the iterable `tasks`, in `workers` processes; yields
    the results in the tasks' order. Tasks are drawn at most `ahead` per worker ahead of the results,
    so that a lazy iterable's tasks are made (and held) only a few at a time."""
    is_cancelled = is_cancelled or (lambda: False)
    tasks = iter(tasks)
    with _process_pool(workers) as (pool, _):
        queued = collections.deque()
        while True:
            try:
                for task in itertools.islice(tasks, ahead * workers - len(queued)):
                    queued.append(pool.submit(_in_worker, fn, task))
                if not queued:
                    return
                future = queued.popleft()
                while True:
                    try:
                        result = future.result(timeout=_POLL)
                        break
                    except concurrent.futures.TimeoutError:
                        if is_cancelled():
                            raise Cancelled() from None
                        if _lost(pool):  # its future may never end (a task queued as the pool broke)
                            raise _gone(is_cancelled) from None
            except BrokenProcessPool:
                raise _gone(is_cancelled) from None
            try:
                yield result
            except GeneratorExit:
                if not queued:  # closed with nothing queued (after its last result): a shared pool goes on
                    return
                raise


def python_executable():
    """The Python that runs worker processes: this one, also inside QGIS, whose sys.executable is
    QGIS itself and whose sys.exec_prefix may come from another Python on the PATH: the one is
    found from where the running interpreter was built and where its standard library is."""
    version = f"{sys.version_info.major}.{sys.version_info.minor}"
    home = os.path.dirname(os.path.dirname(os.__file__))  # .../lib/python3.11 -> .../lib, or Python39\Lib
    executable = os.path.realpath(sys.executable) if sys.executable else ""
    mine = executable.startswith(os.path.realpath(os.path.dirname(home)) + os.sep) or sys.prefix != sys.base_prefix
    if mine and os.path.basename(executable).lower().startswith("python"):  # a venv's python, too
        return sys.executable
    folders = [sysconfig.get_config_var("BINDIR") or "", os.path.join(os.path.dirname(home), "bin"), home]
    for folder in folders:
        for candidate in (f"python{version}", "python3", "python.exe", "python3.exe"):
            path = os.path.join(folder, candidate)
            if folder and os.path.isfile(path):
                return path
    raise InputError(f"workers: no Python {version} interpreter found in {', '.join(filter(None, folders))} to "
                     "start worker processes: use one worker (WORKERS=1, --workers 1)")
