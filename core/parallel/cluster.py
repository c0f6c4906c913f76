# SPDX-License-Identifier: GPL-2.0-or-later
"""Tiles on a dask.distributed cluster: the same tasks and results as pool.run_tasks, each tile's
task reading its own window, the cancel shared through a Dask Event.

The scheduler's address is checked before any work (check_scheduler): its form, then that a Dask
scheduler answers there. While the tiles run, a cluster left without workers is said at once and
ends the run after NO_WORKER_WAIT seconds if none joins; a tile whose workers kept dying, or workers
that cannot import aht, end it with a message that says so."""
import asyncio
import concurrent.futures
import ctypes
import dataclasses
import ipaddress
import os
import re
import threading
import time
import uuid

from ..errors import Cancelled, InputError
from .pool import WorkerLost, one_thread

_POLL = 0.1  # seconds between looks at the tiles and at the caller's cancel
_REMOTE_ASK = 0.5  # seconds between a cluster worker's looks at the cancel flag (a scheduler round trip)
_CONNECT = 5.0  # seconds to reach the scheduler, before any work
_WORKERS_ASK = 1.0  # seconds between looks at how many workers the cluster has
_ASK_TIMEOUT = 10.0  # seconds a look at the cluster may take (a scheduler that is gone)
NO_WORKER_WAIT = 30.0  # seconds a cluster left without workers has to get one, before the run stops
_HOST = re.compile(r"^(?=.{1,253}\.?$)[A-Za-z0-9_](?:[A-Za-z0-9_-]*[A-Za-z0-9_])?"
                   r"(?:\.[A-Za-z0-9_](?:[A-Za-z0-9_-]*[A-Za-z0-9_])?)*\.?$")
_EXAMPLE = "expected the address of a running dask.distributed scheduler, e.g. tcp://host:8786"


def _distributed():
    try:
        import distributed
    except ImportError:
        raise InputError("scheduler: running on a Dask cluster needs dask.distributed (Debian: "
                         "apt install python3-distributed; elsewhere: pip install distributed)") from None
    return distributed


def check_scheduler(address):
    """Refuse, before any work and within about _CONNECT seconds, a scheduler address that is no
    address (its protocol, host or port), or where no Dask scheduler answers."""
    _distributed()
    from distributed.comm import registry
    from distributed.comm.addressing import parse_address, parse_host_port
    if not isinstance(address, str) or not address.strip():
        raise InputError(f"scheduler: {_EXAMPLE}, got {address!r}")
    scheme, loc = parse_address(address.strip())
    try:
        registry.get_backend(scheme)
    except ValueError:
        known = ", ".join(sorted(registry.backends))
        raise InputError(f"scheduler: {address!r} has the protocol {scheme!r}, which Dask does not speak "
                         f"(it speaks {known}): {_EXAMPLE}") from None
    if scheme in ("tcp", "tls", "ws", "wss"):
        try:
            host, port = parse_host_port(loc)
        except ValueError:
            raise InputError(f"scheduler: {address!r} is not HOST:PORT (an IPv6 address in brackets, "
                             f"tcp://[::1]:8786): {_EXAMPLE}") from None
        if not _is_host(host):
            raise InputError(f"scheduler: {address!r}: {host!r} is no host name or address: {_EXAMPLE}")
        if not 0 < port < 65536:
            raise InputError(f"scheduler: {address!r}: {port} is no port (1 to 65535): {_EXAMPLE}")
        _answers(address)


def _is_host(host):
    try:
        ipaddress.ip_address(host)
        return True
    except ValueError:
        return bool(_HOST.match(host))


def _answers(address):
    """Raise InputError unless a Dask server answers at `address` (a connection and Dask's handshake,
    in a thread of its own: the caller may be running an event loop of its own)."""
    from distributed.comm import connect
    failed = []

    async def probe():
        comm = await connect(address, timeout=_CONNECT)
        await comm.close()

    def attempt():
        try:
            asyncio.run(probe())
        except BaseException as e:  # said below, in the caller's thread
            failed.append(e)
    thread = threading.Thread(target=attempt, daemon=True, name="aht-scheduler-probe")
    thread.start()
    thread.join(_CONNECT + 5.0)
    if thread.is_alive() or failed:
        why = f"{type(failed[0]).__name__}: {failed[0]}" if failed else f"no answer in {_CONNECT:g} s"
        raise InputError(f"scheduler: cannot reach a Dask scheduler at {address} ({why}): {_EXAMPLE}")


def on_cluster(fn, tasks, address, is_cancelled, on_result, say=None):
    """pool.run_tasks on the scheduler at `address`; say(message): the cluster's state the user should
    read (no worker left)."""
    distributed = _distributed()
    say = say or (lambda message: None)
    try:
        client = distributed.Client(address, timeout="10s", set_as_default=False)
    except (OSError, TimeoutError, ValueError) as e:
        raise InputError(f"scheduler: cannot reach the Dask scheduler at {address} ({e}): {_EXAMPLE}") from None
    name = f"aht-cancel-{uuid.uuid4().hex}"
    stop = distributed.Event(name, client=client)
    try:
        # The workers may run in other folders: a DEM named relative to this one is sent by its full path.
        # A key by the task's place in the list: unique in the run whatever the tasks are (tiles, or
        # the terrain's blocks, which are tuples).
        futures = [client.submit(_on_dask_worker, fn, _absolute(task), name, key=f"aht-tile-{i}-{name}", pure=False)
                   for i, task in enumerate(tasks)]
        pending = set(futures)
        watch = _Workers(client, address, say)
        try:
            while pending:
                for future in [f for f in pending if f.done()]:
                    pending.discard(future)
                    on_result(_result(future, fn, address))
                    future.release()
                if is_cancelled():
                    raise Cancelled()
                if pending:
                    watch.check()
                    time.sleep(_POLL)
        except BaseException:
            try:
                stop.set()
                client.cancel(list(pending))
            except Exception:  # noqa: BLE001 - a cluster that is gone: the run's own error says why
                pass
            raise
    finally:
        client.close(timeout=_ASK_TIMEOUT)


def _absolute(task):
    path = getattr(task, "path", None)
    if isinstance(path, str) and not os.path.isabs(path) and os.path.exists(path):
        return dataclasses.replace(task, path=os.path.abspath(path))
    return task


def _result(future, fn, address):
    """A tile's result from its future; a tile whose workers kept dying, a scheduler lost, or workers
    that cannot import aht's code, said as such."""
    import distributed
    try:
        return future.result()
    except distributed.KilledWorker:
        raise WorkerLost("a Dask worker was lost (killed, out of memory?) each time it ran a tile: nothing was "
                         "written") from None
    except (asyncio.CancelledError, concurrent.futures.CancelledError):  # only the cluster cancels them
        raise WorkerLost(f"the Dask scheduler at {address} was lost (killed, out of memory?), or it dropped the "
                         "tiles: nothing was written") from None
    except ImportError as e:
        package = fn.__module__.split(".")[0]
        root = os.path.dirname(os.path.dirname(os.path.abspath(__import__(package).__file__)))
        raise InputError(f"scheduler: a Dask worker cannot import aht's code ({e}): every worker needs NumPy, "
                         f"GDAL and pyproj, and aht's {package!r} package importable: start them with its folder "
                         f"on PYTHONPATH (here: PYTHONPATH={root} dask worker ...)") from None


class _Workers:
    """Looks at the cluster's workers every _WORKERS_ASK seconds: none left is said at once, and ends
    the run once none has joined for NO_WORKER_WAIT seconds."""

    def __init__(self, client, address, say):
        self.client, self.address, self.say = client, address, say
        self.asked, self.none_since = 0.0, None

    def check(self):
        now = time.monotonic()
        if now - self.asked < _WORKERS_ASK:
            return
        self.asked = now
        try:
            count = len(self.client.nthreads(callback_timeout=_ASK_TIMEOUT))
        except Exception as e:  # noqa: BLE001 - whatever a lost scheduler raises
            raise WorkerLost(f"the Dask scheduler at {self.address} was lost ({type(e).__name__}: {e}): "
                             "nothing was written") from None
        if count:
            if self.none_since is not None:
                self.say(f"a Dask worker joined the scheduler at {self.address}: the tiles go on")
            self.none_since = None
            return
        if self.none_since is None:
            self.none_since = now
            self.say(f"no Dask worker is left at the scheduler {self.address} (lost: killed, out of memory?): "
                     f"waiting up to {NO_WORKER_WAIT:g} s for one to join")
        elif now - self.none_since >= NO_WORKER_WAIT:
            raise WorkerLost(f"no Dask worker is left at the scheduler {self.address} (lost: killed, out of "
                             f"memory?) and none joined in {NO_WORKER_WAIT:g} s: nothing was written")


def _on_dask_worker(fn, task, name):
    import distributed

    _adaptive_malloc()
    one_thread()
    stop = distributed.Event(name)
    last = [0.0, False]

    def is_cancelled():
        now = time.monotonic()
        if now - last[0] > _REMOTE_ASK:
            last[:] = [now, stop.is_set()]
        return last[1]
    return fn(task, is_cancelled)


# glibc's mallopt() parameters (malloc.h), and the largest mmap threshold its adaptive rule reaches
# on 64-bit systems (DEFAULT_MMAP_THRESHOLD_MAX), with the trim threshold it then sets, twice that.
_M_TRIM_THRESHOLD, _M_MMAP_THRESHOLD = -1, -3
_MMAP_THRESHOLD_MAX = 32 << 20
_malloc_set = False


def _adaptive_malloc():
    """Undo, in this process, what Dask's nanny does to glibc's malloc: it starts its workers with
    MALLOC_TRIM_THRESHOLD_=65536, and any such setting also turns glibc's adaptive mmap threshold
    off, so every numpy temporary over 128 KiB is mapped afresh and its pages faulted in: the engine
    then takes 1.4 times the CPU on a tile (measured). The thresholds are set where glibc's own rule
    would take them, once per process; elsewhere than glibc, nothing is done."""
    global _malloc_set
    if _malloc_set or not any(name in os.environ for name in (
            "MALLOC_TRIM_THRESHOLD_", "MALLOC_MMAP_THRESHOLD_", "MALLOC_TOP_PAD_", "MALLOC_MMAP_MAX_")):
        return
    _malloc_set = True
    try:
        libc = ctypes.CDLL("libc.so.6")
        libc.mallopt(_M_MMAP_THRESHOLD, _MMAP_THRESHOLD_MAX)
        libc.mallopt(_M_TRIM_THRESHOLD, 2 * _MMAP_THRESHOLD_MAX)
    except (OSError, AttributeError):  # not glibc
        pass
