"""The one output policy of every command that writes a file (README.md, "Output files").

Before anything is computed, :func:`check_target` refuses a target that would cost the user data:
the input or config itself, a device, FIFO or folder, a name ending in a slash, a read-only file,
a name with a NUL or too long for the file system, or a name of fpend's own temporary files.
Writing then goes through :func:`atomic_write`: a temporary file ``.NAME.tmp-PID-XXXXXXXX`` in the
target's folder, renamed onto the target on success and deleted on any failure, Ctrl-C, SIGTERM or
SIGHUP (see :func:`signals_as_exceptions`). A SIGKILL cannot be caught; the PID in the name lets
the next write to the same folder recognise a dead process's temporary file and remove it.
"""

from __future__ import annotations

import errno
import os
import re
import signal
import stat
import sys
import tempfile
from collections.abc import Iterator, Sequence
from contextlib import contextmanager
from pathlib import Path

from .errors import FpendError, UsageError

__all__ = [
    "Terminated",
    "WriteError",
    "atomic_write",
    "check_target",
    "is_temp_name",
    "remove_stale_temps",
    "signals_as_exceptions",
    "temp_prefix",
]

MAX_NAME_BYTES = 255  # NAME_MAX of the usual file systems (ext4, xfs, tmpfs, APFS)
_TEMP_NAME = re.compile(r"^\.(?P<target>.+)\.tmp-(?P<pid>\d+)-[A-Za-z0-9_]+(\.[A-Za-z0-9]+)?$")


class WriteError(FpendError):
    """The output could not be written (disk full, I/O error): exit 3, the old file untouched."""

    exit_code = 3


class Terminated(BaseException):
    """SIGTERM or SIGHUP arrived: unwinds like KeyboardInterrupt so temporary files are removed."""

    def __init__(self, signum: int) -> None:
        super().__init__(signum)
        self.signum = signum

    @property
    def name(self) -> str:
        return signal.Signals(self.signum).name


# --------------------------------------------------------------------------- names


def temp_prefix(target: Path) -> str:
    """Prefix of this process's temporary files for ``target``."""
    return f".{target.name}.tmp-{os.getpid()}-"


def is_temp_name(name: str) -> bool:
    """Whether a file name is one of fpend's temporary output files."""
    return _TEMP_NAME.match(name) is not None


def _pid_alive(pid: int) -> bool:
    if pid == os.getpid():
        return True
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:  # someone else's live process
        return True
    return True


def remove_stale_temps(folder: Path) -> list[Path]:
    """Delete fpend temporary files in ``folder`` whose writing process is gone; return them."""
    removed: list[Path] = []
    try:
        entries = list(os.scandir(folder))
    except OSError:
        return removed
    for entry in entries:
        m = _TEMP_NAME.match(entry.name)
        if m is None or _pid_alive(int(m.group("pid"))):
            continue
        try:
            if entry.is_file(follow_symlinks=False):
                os.unlink(entry.path)
                removed.append(Path(entry.path))
        except OSError:
            pass
    return removed


def check_name(name: str) -> str | None:
    """Why ``name`` (an output file name from a config) cannot be used, or None."""
    if "\0" in name:
        return "contains a NUL character"
    if name.endswith(("/", os.sep)):
        return "names a folder (ends with a slash); give a file name"
    base = name.rstrip("/").rsplit("/", 1)[-1]
    if base in ("", ".", ".."):
        return "names a folder; give a file name"
    if len(os.fsencode(base)) > MAX_NAME_BYTES:
        return f"file name is longer than {MAX_NAME_BYTES} bytes"
    if is_temp_name(base):
        return "is the name of an fpend temporary file"
    return None


def _same_file(a: Path, b: Path) -> bool:
    try:
        return os.path.samefile(a, b)
    except (OSError, ValueError):
        try:
            return a.resolve() == b.resolve()
        except (OSError, RuntimeError, ValueError):
            return False


def check_target(target: str | os.PathLike[str], protected: Sequence[tuple[str, str | os.PathLike[str]]] = (),
                 create_folder: bool = False) -> Path:
    """Refuse (UsageError, exit 2) an output ``target`` that would destroy data or cannot be a file.

    ``protected`` lists ``(what, path)`` pairs the output must not be, e.g. ``("the config", cfg)``;
    with ``create_folder`` a missing folder is fine (the writer creates it), else it is refused.
    """
    raw = os.fspath(target)
    why = check_name(raw)
    if why is not None:
        raise UsageError(f"{raw!r}: output {why}" if "\0" in raw else f"{raw}: output {why}")
    path = Path(raw)
    for what, other in protected:
        if _same_file(path, Path(other)):
            raise UsageError(f"{path}: output would overwrite {what}; give another name with -o")
    try:
        st = os.stat(path)
    except FileNotFoundError:
        folder = path.parent
        if not create_folder and not folder.is_dir():
            raise UsageError(f"{path}: output folder {folder} does not exist") from None
        return path
    except NotADirectoryError:
        folder = path.parent
        blocker = next((c for c in (folder, *folder.parents) if c.exists() and not c.is_dir()), folder)
        raise UsageError(f"cannot create folder {folder}: {blocker} is a file, not a folder") from None
    except OSError as err:
        raise UsageError(f"{path}: cannot use as output: {err.strerror or err}") from None
    if stat.S_ISDIR(st.st_mode):
        raise UsageError(f"{path}: output is a folder; give a file name")
    if not stat.S_ISREG(st.st_mode):
        raise UsageError(f"{path}: output exists and is not a regular file (device, FIFO or socket); "
                         "fpend replaces regular files only")
    if not st.st_mode & 0o222:
        raise UsageError(f"{path}: output is read-only; make it writable (chmod u+w) or remove it to replace it")
    return path


# --------------------------------------------------------------------------- writing


@contextmanager
def atomic_write(target: Path, suffix: str = "") -> Iterator[Path]:
    """Yield a temporary path in ``target``'s folder (ending in ``suffix``, for writers that choose
    a format by it); rename it onto ``target`` on a clean exit.

    Any exception (KeyboardInterrupt, :class:`Terminated` included) deletes the temporary file and
    leaves ``target`` as it was; an OSError becomes a one-line :class:`WriteError`.
    """
    folder = target.parent if str(target.parent) else Path(".")
    remove_stale_temps(folder)
    try:
        fd, tmp = tempfile.mkstemp(prefix=temp_prefix(target), dir=folder, suffix=suffix)
    except OSError as err:
        raise UsageError(f"cannot write in {folder}: {err.strerror or err}") from None
    os.close(fd)
    tmp_path = Path(tmp)
    try:
        yield tmp_path
        apply_default_mode(tmp_path)
        os.replace(tmp_path, target)
    except (OSError, RuntimeError) as err:
        _unlink(tmp_path)
        if isinstance(err, RuntimeError) and not is_write_failure(err):
            raise
        raise as_write_error(target, err) from None
    except BaseException as err:
        if isinstance(err, Terminated):
            acknowledge_termination()  # the cleanup below must not be interrupted again
        _unlink(tmp_path)
        raise


def is_write_failure(err: BaseException) -> bool:
    """An OSError, or the RuntimeError HDF5 raises through h5py (h5netcdf, xarray) when it cannot
    flush: a full disk or an I/O error while writing."""
    if isinstance(err, OSError):
        return True
    text = str(err)
    return isinstance(err, RuntimeError) and ("write failed" in text or "errno = 28" in text)


def _os_reason(err: BaseException) -> str:
    """The OS reason behind an OSError (h5py hides errno in its message)."""
    code = getattr(err, "errno", None)
    text = str(err)
    if code == errno.ENOSPC or "No space left" in text or "errno = 28" in text:
        return "no space left on the device"
    if code == errno.EDQUOT or "Disk quota" in text:
        return "disk quota exceeded"
    if getattr(err, "strerror", None):
        return str(err.strerror)
    return text.splitlines()[0] if text else type(err).__name__


def as_write_error(target: Path, err: BaseException) -> WriteError:
    """A one-line WriteError for an error raised while writing ``target``."""
    return WriteError(f"{target}: cannot write the output: {_os_reason(err)}; nothing was replaced")


def _unlink(path: Path) -> None:
    try:
        path.unlink(missing_ok=True)
    except OSError:
        pass


def apply_default_mode(path: Path) -> None:
    """Give the file the permissions a plain ``open`` would (mkstemp makes it 0600)."""
    try:
        umask = os.umask(0)
        os.umask(umask)
        os.chmod(path, 0o666 & ~umask)
    except OSError:
        pass


# --------------------------------------------------------------------------- signals


_pending: int | None = None  # the SIGTERM/SIGHUP being delivered, until the run has unwound
_REDELIVER_SECONDS = 0.25


def acknowledge_termination() -> None:
    """The Terminated exception has reached code that acts on it: stop re-delivering it."""
    global _pending
    _pending = None
    signal.setitimer(signal.ITIMER_REAL, 0.0)


@contextmanager
def signals_as_exceptions() -> Iterator[None]:
    """Turn SIGTERM and SIGHUP into :class:`Terminated` (main thread only) for the block.

    A Python exception raised by a signal handler is lost when it lands in a finalizer (a
    ``__del__`` of llvmlite or h5py, say); so until someone acknowledges it, the exception is
    raised again every quarter second (SIGALRM) and one of them reaches the run's cleanup.
    """
    import threading

    if threading.current_thread() is not threading.main_thread():
        yield
        return

    def handler(signum: int, frame: object) -> None:
        global _pending
        _pending = signum
        signal.setitimer(signal.ITIMER_REAL, _REDELIVER_SECONDS)
        raise Terminated(signum)

    def redeliver(signum: int, frame: object) -> None:
        if _pending is not None:
            signal.setitimer(signal.ITIMER_REAL, _REDELIVER_SECONDS)
            raise Terminated(_pending)

    def unraisable(info: sys.UnraisableHookArgs) -> None:
        if not isinstance(info.exc_value, Terminated):  # a lost Terminated is raised again: no noise
            old_hook(info)

    old_hook = sys.unraisablehook
    sys.unraisablehook = unraisable
    previous = {}
    for sig, func in ((signal.SIGTERM, handler), (signal.SIGHUP, handler), (signal.SIGALRM, redeliver)):
        previous[sig] = signal.signal(sig, func)
    try:
        yield
    except Exception:
        if _pending is not None:
            # an error while the signal's exception is on its way is its consequence (the exception
            # landed inside a library, numba's compiler say, which then failed its own way): the
            # run was terminated, and says so
            raise Terminated(_pending) from None
        raise
    finally:
        acknowledge_termination()
        for sig, old in previous.items():
            signal.signal(sig, old)
        sys.unraisablehook = old_hook
