# SPDX-License-Identifier: GPL-2.0-or-later
"""Writing a file so that nothing is lost or left behind, and nothing else is touched: checked before
the work, written in the run's private directory beside the target, moved onto it only when complete.

A run's temporary files (the output's part file, the writer's parts, the tiles' results) all live in
ONE directory of its own (RunDirectory), made by tempfile.mkdtemp beside the output: mode 0700, so no
other user can put, swap or link a file in it; the same file system, so the final rename is atomic.
Every file in it is created anew (O_CREAT | O_EXCL | O_NOFOLLOW, relative to a descriptor held on the
directory), and nothing read back from it is unpickled (numpy's .npy / .npz with allow_pickle=False,
SQLite's files). Whoever may write in the output folder may still rename the directory itself and
put another at its name; so the run reaches it by its descriptor (in this process; libraries by
/proc/self/fd/N/NAME), a worker checks that the directory it opens is the run's (device and inode),
GeoPackages keep their journals in memory and their lock (a library reaches each file by its path
once), and a file a library opened by its path is checked to be the run's own (check_open): such a
run fails in one line, and never writes through a link (SQLite opens with O_NOFOLLOW) nor loads a
file of another's.

A failure, a cancel or a signal removes the directory and leaves an existing target as it was. Only
a SIGKILL (or a power cut) can leave one: it holds a marker with its run's process id and that
process's start time (the boot's and the machine's too), and the next run in that folder removes it
once that process is gone. Nothing else is ever removed: no file of the user's, whatever its name.
"""
import contextlib
import errno
import fcntl
import json
import os
import re
import shutil
import socket
import sqlite3
import stat
import struct
import sys
import tempfile
from dataclasses import dataclass

from .errors import InputError, OutputError

RUN_PREFIX = ".aht-run-"  # a run's directory: this, then tempfile.mkdtemp's 8 characters
MARKER = "aht-run"  # the file in it that says whose it is (_marker_record)
_RUN = re.compile(r"^\.aht-run-[a-z0-9_]{8}$")
_JOURNALS = ("-journal", "-wal", "-shm")
_NOFOLLOW = getattr(os, "O_NOFOLLOW", 0)
_FLAGS = _NOFOLLOW | getattr(os, "O_BINARY", 0) | getattr(os, "O_CLOEXEC", 0)
_CREATE = os.O_WRONLY | os.O_CREAT | os.O_EXCL | _FLAGS
_READ = os.O_RDONLY | _FLAGS
_DIRECTORY = os.O_RDONLY | getattr(os, "O_DIRECTORY", 0) | _NOFOLLOW | getattr(os, "O_CLOEXEC", 0)
_FD_PATHS = sys.platform.startswith("linux") and os.path.isdir("/proc/self/fd")
_HAS_DIR_FD = os.open in os.supports_dir_fd and os.name == "posix"
_FS_IOC_GETFLAGS = 0x80086601
_IMMUTABLE, _APPEND_ONLY = 0x10, 0x20


def check_output_path(path, inputs=(), extensions=(".gpkg",)):
    """Raise InputError if `path` could not be written: call it before long work.

    inputs: files the run reads, which the output must not be; extensions: the endings allowed."""
    target = os.path.abspath(os.fspath(path))
    folder, base = os.path.split(target)
    if os.path.isdir(target):
        raise InputError(f"{target} is a folder: expected the path of a {extensions[0]} file")
    if not base.lower().endswith(extensions):
        raise InputError(f"{base}: expected a file name ending in {' or '.join(extensions)}")
    if not os.path.isdir(folder):
        above = folder
        while above and not os.path.exists(above):
            above = os.path.dirname(above) if os.path.dirname(above) != above else ""
        if above and not os.path.isdir(above):
            raise InputError(f"{above} is a file, not a folder: choose an output in a folder")
        raise InputError(f"the folder {folder} does not exist: create it or choose another")
    for source in inputs:
        if source and _same_file(target, os.fspath(source)):
            raise InputError(f"{target} is the input {source}: writing it would destroy what is being read; "
                             "choose another output file")
    if not os.access(folder, os.W_OK):
        raise InputError(f"cannot write in the folder {folder}: choose another folder")
    # os.access() says yes to root everywhere, /proc and /sys included: make a run's directory to be
    # sure, and the part file in it, named as the target (a name too long fails here, not after the work).
    try:
        probe = tempfile.mkdtemp(prefix=RUN_PREFIX, dir=folder)
    except OSError as e:
        raise InputError(f"cannot write in the folder {folder} ({e.strerror}): choose another folder") from None
    run = None
    try:
        run = RunDirectory(probe, *_new_directory(probe), True)
        run.create(base).close()
    except OutputError as e:
        raise InputError(str(e)) from None
    except OSError as e:
        if e.errno == errno.ENAMETOOLONG:
            raise InputError(f"the file name {base} is too long ({len(base)} characters): more than the folder "
                             "allows; choose a shorter name") from None
        raise InputError(f"cannot write in the folder {folder} ({e.strerror}): choose another folder") from None
    finally:
        if run is not None:
            run.close()
        else:
            _remove_if_ours(probe)
    if os.path.lexists(target):
        _check_replaceable(target)


@dataclass(frozen=True)
class RunFile:
    """A file of a run's directory as another process (a worker) reaches it: picklable, and checked
    there to be the run's directory (its device and inode), not one put at its name since."""

    directory: str
    identity: tuple
    name: str

    @contextlib.contextmanager
    def reached(self):
        """The run's directory (a RunDirectory that removes nothing when it closes), checked."""
        run = RunDirectory._reach(self.directory, self.identity)
        try:
            yield run
        finally:
            run._release()

    def open(self):
        """The file, opened for reading (binary; never through a symbolic link)."""
        with self.reached() as run:
            return run.open(self.name)


class RunDirectory:
    """One run's private directory beside its output (see the module's docstring): run_directory()
    makes one; its files are named without a folder, and path(name) is how a library opens one."""

    def __init__(self, path, fd, identity, own):
        self.directory, self._fd, self.identity, self._own = path, fd, identity, own
        self.folder = os.path.dirname(path)

    @classmethod
    def made(cls, folder, log=lambda message: None):
        """A new run's directory in `folder` (close() removes it), once the directories of killed runs
        there are removed (remove_stale_parts)."""
        folder = os.path.abspath(os.fspath(folder))
        remove_stale_parts(folder, log)
        try:
            path = tempfile.mkdtemp(prefix=RUN_PREFIX, dir=folder)  # mode 0700, a name no one can know ahead
        except OSError as e:
            raise _output_error(e, folder, folder) from None
        run = None
        try:
            run = cls(path, *_new_directory(path), True)
            with run.create(MARKER, "w", encoding="ascii") as f:
                json.dump(_marker_record(), f)
        except BaseException as e:
            if run is not None:
                run.close()
            else:
                _remove_if_ours(path)
            if isinstance(e, OSError):
                raise _output_error(e, folder, folder) from None
            raise
        return run

    @classmethod
    def _reach(cls, path, identity):
        """The directory at `path` if it is still the one of `identity`; else OutputError."""
        fd = None
        try:
            if _HAS_DIR_FD:
                fd = os.open(path, _DIRECTORY)
                info = os.fstat(fd)
            else:
                info = os.lstat(path)
                if not stat.S_ISDIR(info.st_mode):
                    raise OutputError(f"{path} is no longer the run's folder")
        except OSError as e:
            raise OutputError(f"the run's folder {path} is gone ({e.strerror}): something removed or moved it; "
                              "nothing was written") from None
        if (info.st_dev, info.st_ino) != tuple(identity):
            if fd is not None:
                os.close(fd)
            raise OutputError(f"the run's folder {path} was replaced by another one while the run went on; "
                              "nothing was written")
        return cls(path, fd, tuple(identity), False)

    def path(self, name):
        """The path of the file `name` in the directory for a library (sqlite3, GDAL, numpy) of this
        process: where there is /proc, through the descriptor, so that it is this directory whatever
        has been put at its name since."""
        if self._fd is not None and _FD_PATHS:
            return f"/proc/self/fd/{self._fd}/{name}"
        return os.path.join(self.directory, name)

    def file(self, name):
        """The file `name` as a worker process reaches it (RunFile)."""
        return RunFile(self.directory, self.identity, name)

    def _os_path(self, name):
        """(path, dir_fd) for os functions: relative to the descriptor where there is one."""
        if "/" in name or os.sep in name or name in ("", ".", ".."):
            raise ValueError(f"expected a file name in the run's folder, got {name!r}")
        return (name, self._fd) if self._fd is not None else (os.path.join(self.directory, name), None)

    def create(self, name, mode="wb", encoding=None):
        """A new file `name`, opened for writing (mode "wb" or "w"): an error if anything is there."""
        path, fd = self._os_path(name)
        handle = os.open(path, _CREATE, 0o600, dir_fd=fd)
        try:
            return os.fdopen(handle, mode, encoding=encoding)
        except BaseException:
            os.close(handle)
            raise

    def reserve(self, name):
        """A new empty file `name`, for a library to open by its path (the result): that path is then
        a file this run made, no link to anything else."""
        self.create(name).close()
        return self.path(name)

    def open(self, name):
        """The file `name` opened for reading (binary), never through a symbolic link."""
        path, fd = self._os_path(name)
        handle = os.open(path, _READ, dir_fd=fd)
        try:
            if not stat.S_ISREG(os.fstat(handle).st_mode):
                raise OutputError(f"{name} in the run's folder is not a file")
            return os.fdopen(handle, "rb")
        except BaseException:
            os.close(handle)
            raise

    def check_open(self, name):
        """OutputError unless this process has the file `name` of the directory open (where there is
        /proc): a library that opened it by its path (SQLite, GDAL: they resolve /proc's link to the
        directory's path) opened this one, and not one at that path in a directory put in its place."""
        if self._fd is None or not _FD_PATHS:
            return
        try:
            info = os.stat(name, dir_fd=self._fd, follow_symlinks=False)
        except OSError:
            info = None
        for entry in os.listdir("/proc/self/fd") if info is not None else ():
            try:
                other = os.stat(f"/proc/self/fd/{entry}")  # the file open there
            except OSError:
                continue
            if (other.st_dev, other.st_ino) == (info.st_dev, info.st_ino):
                return
        raise OutputError(f"the run's folder {self.directory} was replaced by another one while the run went on "
                          f"({name} was written elsewhere); nothing was written")

    def remove(self, name):
        """Remove the file `name` if it is there."""
        path, fd = self._os_path(name)
        with contextlib.suppress(OSError):
            os.unlink(path, dir_fd=fd)

    def replace(self, name, target):
        """Move the file `name` onto `target` (beside the directory: atomic)."""
        path, fd = self._os_path(name)
        os.replace(path, target, src_dir_fd=fd)

    def close(self):
        """Remove the directory and everything in it (only the run's own: no one else can write in it)."""
        try:
            if self._own:
                self._own = False
                _discard(self._fd, self.directory, self.identity)
        finally:
            self._release()

    def _release(self):
        if self._fd is not None:
            with contextlib.suppress(OSError):
                os.close(self._fd)
        self._fd = None


@contextlib.contextmanager
def run_directory(folder, log=lambda message: None):
    """`with run_directory(folder) as run:` a run's private directory in `folder` (RunDirectory), removed
    on the way out whatever happens; the directories of killed runs there are removed first."""
    run = RunDirectory.made(folder, log)
    try:
        yield run
    finally:
        run.close()


@contextlib.contextmanager
def written_atomically(target, log=lambda message: None, run=None):
    """`with written_atomically(target) as part:` write the file at the path `part` (in the run's
    directory, named as the target; it is not there yet: the writer creates it); on a normal exit it
    replaces `target`, on any exception it is removed (with the journals SQLite may have left).

    run: the RunDirectory of the run, beside the target; None: one made for this file alone."""
    target = os.path.abspath(os.fspath(target))
    folder, base = os.path.split(target)
    with contextlib.ExitStack() as stack:
        if run is None:
            run = stack.enter_context(run_directory(folder, log))
        elif os.path.realpath(run.folder) != os.path.realpath(folder):
            raise ValueError(f"the run's folder {run.directory} is not beside {target}")
        part = run.path(base)
        try:
            if os.path.exists(target):
                log(f"overwriting {target}")
            try:
                with _sqlite_opened_once():
                    yield part
            except OutputError:
                raise
            except (OSError, sqlite3.Error) as e:
                raise _output_error(e, folder, target) from None
            try:
                run.replace(base, target)
            except PermissionError as e:
                raise InputError(f"cannot replace {target} ({e.strerror}): it may be open in another program; "
                                 "close it there or choose another file name") from None
            except OSError as e:
                raise _output_error(e, folder, target) from None
        except BaseException:
            for name in (base, *(base + journal for journal in _JOURNALS)):
                run.remove(name)
            raise


@contextlib.contextmanager
def _sqlite_opened_once():
    """GDAL's SQLite files (GeoPackages) keep their journals in memory and their lock until closed: SQLite
    then reaches the file by its path once, when it opens it (see check_open). Without the lock it looks
    for a journal by the path at every transaction; a run's folder swapped meanwhile has a link there,
    which SQLite refuses to open: a statement fails, and fiona and GDAL's close only log that."""
    from osgeo import gdal

    # The host's own pragmas kept, the lock after them.
    pragmas = ",".join(filter(None, [gdal.GetConfigOption("OGR_SQLITE_PRAGMA"), "locking_mode=EXCLUSIVE"]))
    options = {"OGR_SQLITE_JOURNAL": "MEMORY", "OGR_SQLITE_PRAGMA": pragmas}
    previous = {key: gdal.GetThreadLocalConfigOption(key, None) for key in options}
    for key, value in options.items():
        gdal.SetThreadLocalConfigOption(key, value)
    try:
        yield
    finally:
        for key, value in previous.items():
            gdal.SetThreadLocalConfigOption(key, value)


def created(path, mode="wb", encoding=None):
    """A new file at `path` (in a run's directory: a RunDirectory's path()) opened for writing: an error
    if anything is there, a symbolic link included. Its mode is a new file's (the umask's): it becomes
    the output."""
    handle = os.open(path, _CREATE, 0o666)
    try:
        return os.fdopen(handle, mode, encoding=encoding)
    except BaseException:
        os.close(handle)
        raise


def remove_stale_parts(folder, log=lambda message: None):
    """Remove the directories that killed runs left in `folder`: only those a run of ours can prove it
    made (our name, a directory of this user's, our marker in it) and whose process is gone."""
    try:
        names = os.listdir(folder)
    except OSError:
        return
    for name in names:
        if not _RUN.match(name):
            continue
        path = os.path.join(folder, name)
        try:
            info = os.lstat(path)
            if not stat.S_ISDIR(info.st_mode) or (hasattr(os, "geteuid") and info.st_uid != os.geteuid()):
                continue
            fd = os.open(path, _DIRECTORY) if _HAS_DIR_FD else None
        except OSError:
            continue
        try:
            if fd is not None and (os.fstat(fd).st_dev, os.fstat(fd).st_ino) != (info.st_dev, info.st_ino):
                continue
            record = _read_marker(fd, path)
            if record is None or not _process_gone(record):
                continue
            if _discard(fd, path, (info.st_dev, info.st_ino)):
                log(f"removed {path}, left by a run that was killed")
        except OSError:
            pass
        finally:
            if fd is not None:
                os.close(fd)


def disk_full(error, folder):
    """Whether `error` (raised while writing into `folder`) means the disk is full."""
    text = str(error).lower()
    if getattr(error, "errno", None) == errno.ENOSPC or "disk is full" in text or "no space left" in text:
        return True
    try:
        return shutil.disk_usage(folder).free < 1 << 20
    except OSError:
        return False


def _new_directory(path):
    """(descriptor or None, identity) of the directory tempfile.mkdtemp just made at `path`; OutputError
    if what is there now is not it (not this user's, open to others)."""
    fd = os.open(path, _DIRECTORY) if _HAS_DIR_FD else None
    info = os.fstat(fd) if fd is not None else os.lstat(path)
    if not _ours(info):
        if fd is not None:
            os.close(fd)
        raise OutputError(f"{path} was replaced by another folder as soon as it was made; nothing was written")
    return fd, (info.st_dev, info.st_ino)


def _ours(info):
    """Whether lstat's `info` is of a directory a run of this user's made (closed to others)."""
    return (stat.S_ISDIR(info.st_mode) and not stat.S_IMODE(info.st_mode) & 0o077
            and (not hasattr(os, "geteuid") or info.st_uid == os.geteuid()))


def _remove_if_ours(path):
    """Remove the empty directory at `path` if it is one of ours: not one put at its name by another user."""
    with contextlib.suppress(OSError):
        if _ours(os.lstat(path)):
            os.rmdir(path)


# -- whose a directory is ----------------------------------------------------------------------

def _marker_record(pid=None):
    """What a run's marker says: its process (id, start time), the boot and the machine it runs on."""
    pid = os.getpid() if pid is None else pid
    return {"aht": 1, "pid": pid, "start": _process_start(pid), "boot": _boot_id(), "host": socket.gethostname()}


def _read_marker(fd, path):
    """The marker's record, or None if there is none that is ours (a file, small, our JSON)."""
    try:
        handle = os.open(MARKER, _READ, dir_fd=fd) if fd is not None else os.open(os.path.join(path, MARKER), _READ)
    except OSError:
        return None
    try:
        info = os.fstat(handle)
        if not stat.S_ISREG(info.st_mode) or info.st_size > 4096:
            return None
        record = json.loads(os.read(handle, 4096).decode("ascii"))
    except (OSError, ValueError):
        return None
    finally:
        os.close(handle)
    if not isinstance(record, dict) or record.get("aht") != 1 or not isinstance(record.get("pid"), int):
        return None
    return record


def _process_gone(record):
    """Whether the run of the marker's record has ended: False when that cannot be told (another
    machine's run, a process with that id whose start time is not known)."""
    if record.get("host") != socket.gethostname():
        return False
    boot = _boot_id()
    if boot and record.get("boot") and boot != record["boot"]:
        return True  # the machine restarted since: every process of that boot is gone
    pid = record["pid"]
    if pid <= 0:
        return False
    start = _process_start(pid)
    if start == "gone":
        return True
    if start is None or record.get("start") is None:
        return False
    return start != record["start"]  # another process that was given the same id


def _process_start(pid):
    """The start time of process `pid` (a number that only its own process has), "gone" if there is
    no such process, None if it cannot be told."""
    if sys.platform.startswith("linux") and os.path.isdir("/proc/self"):
        try:
            with open(f"/proc/{int(pid)}/stat", "rb") as f:
                fields = f.read().rsplit(b")", 1)[1].split()
            return int(fields[19])  # starttime (field 22), in clock ticks since the boot
        except FileNotFoundError:
            return "gone"
        except (OSError, IndexError, ValueError):
            return None
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return "gone"
    except OSError:
        return None
    return None  # there is one, and its start time is not known here: taken for the run's


def _boot_id():
    try:
        with open("/proc/sys/kernel/random/boot_id", encoding="ascii") as f:
            return f.read().strip()
    except OSError:
        return None


# -- removing a run's directory ----------------------------------------------------------------

def _discard(fd, path, identity):
    """Remove a run's directory (reached by its descriptor where there is one): its files, the marker
    last, then itself: never a link's target, never a directory in it (a run makes none). If it cannot
    be removed (moved meanwhile, or a file added by a killed run's worker), its marker is put back, so
    that a later run removes it."""
    def at(name):
        return (name, fd) if fd is not None else (os.path.join(path, name), None)
    marker = None
    with contextlib.suppress(OSError):
        handle = os.open(at(MARKER)[0], _READ, dir_fd=at(MARKER)[1])
        try:
            marker = os.read(handle, 4096)
        finally:
            os.close(handle)
    # A killed run's workers may still add a file for a moment: empty it and remove it, again until
    # it is gone (bounded), the marker last each time.
    for _ in range(200):
        try:
            others = [name for name in os.listdir(fd if fd is not None else path) if name != MARKER]
        except OSError:
            return False
        for name in others:
            with contextlib.suppress(OSError):
                os.unlink(at(name)[0], dir_fd=at(name)[1])
        with contextlib.suppress(OSError):
            os.unlink(at(MARKER)[0], dir_fd=at(MARKER)[1])
        for candidate in (path, _moved_to(fd)):
            with contextlib.suppress(OSError):
                info = os.lstat(candidate) if candidate else None
                if info is not None and stat.S_ISDIR(info.st_mode) and (info.st_dev, info.st_ino) == tuple(identity):
                    os.rmdir(candidate)
                    return True
    if marker:
        with contextlib.suppress(OSError):
            handle = os.open(at(MARKER)[0], _CREATE, 0o600, dir_fd=at(MARKER)[1])
            try:
                os.write(handle, marker)
            finally:
                os.close(handle)
    return False


def _moved_to(fd):
    if fd is None or not _FD_PATHS:
        return None
    try:
        return os.readlink(f"/proc/self/fd/{fd}")
    except OSError:
        return None


# -- the rest -----------------------------------------------------------------------------------

def _output_error(error, folder, target):
    if disk_full(error, folder):
        return OutputError(f"the disk is full at {folder}: free some space or choose another folder "
                           f"({os.path.basename(target)} was not written; an existing one is kept)")
    if isinstance(error, OSError):
        reason = error.strerror or str(error)
        return OutputError(f"cannot write {target} ({reason}): choose another folder")
    return error


def _same_file(a, b):
    if os.path.realpath(a) == os.path.realpath(b):
        return True
    try:
        return os.path.exists(a) and os.path.exists(b) and os.path.samefile(a, b)
    except OSError:
        return False


def _check_replaceable(target):
    """An immutable or append-only target (chattr +i, +a) cannot be replaced, even by root."""
    flags = 0
    try:
        with open(target, "rb") as f:
            flags = struct.unpack("l", fcntl.ioctl(f.fileno(), _FS_IOC_GETFLAGS, struct.pack("l", 0)))[0]
    except OSError:
        pass  # not a file system that has them
    if flags & (_IMMUTABLE | _APPEND_ONLY):
        mark = "immutable" if flags & _IMMUTABLE else "append-only"
        raise InputError(f"cannot replace {target}: it is marked {mark} (chattr); remove the mark "
                         "(chattr -i, -a) or choose another file name")
