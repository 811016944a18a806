"""The single-run output file: written to a temporary file in the target folder and renamed into
place on success (the output policy of :mod:`fpend.outputs`); root attributes and provenance."""

from __future__ import annotations

import datetime as _dt
import os
import tempfile
from collections.abc import Sequence
from pathlib import Path
from types import TracebackType
from typing import Any

import h5py

import fpend
from fpend import outputs
from fpend.errors import UsageError
from fpend.result import SystemTable

from .groups import GroupWriters
from .values import _CHUNK_CACHE_BYTES, _set_attrs


class OutputFile(GroupWriters):
    """Context manager for one fpend output file, written atomically.

    ``config_resolved`` (root attribute) and ``system`` (group ``/system``) are the provenance
    of :mod:`fpend.provenance`. ``path`` must pass :func:`fpend.outputs.check_target` (not one of
    ``protected``, not a device, folder or read-only file). Writes into ``.NAME.tmp-PID-XXXX`` in
    the folder of ``path`` (created when missing); a clean exit renames it onto ``path``, any
    exception (KeyboardInterrupt, SIGTERM/SIGHUP included) deletes it, and the folders it created,
    and leaves ``path`` alone; an OSError (a full disk) becomes a one-line WriteError.
    """

    def __init__(
        self,
        path: str | os.PathLike[str],
        config_text: str,
        config_resolved: str | None = None,
        system: SystemTable | None = None,
        protected: Sequence[tuple[str, str | os.PathLike[str]]] = (),
    ) -> None:
        self.path = Path(path)
        self.config_text = str(config_text)
        self.config_resolved = config_resolved
        self.system = system
        self.protected = tuple(protected)
        self._created: list[Path] = []  # output folders this file created (removed again on failure)
        self.tmp_path: Path | None = None
        self._file: h5py.File | None = None

    # -- context management

    def __enter__(self) -> OutputFile:
        # the output policy (fpend/outputs.py): refuse targets that would cost data, before any work
        outputs.check_target(self.path, self.protected, create_folder=True)
        folder = self.path.parent if str(self.path.parent) else Path(".")
        self._created = self._make_folder(folder)
        outputs.remove_stale_temps(folder)
        try:
            fd, tmp = tempfile.mkstemp(prefix=outputs.temp_prefix(self.path), dir=folder)
        except OSError as err:
            self._remove_created()
            raise UsageError(f"cannot write in {folder}: {err.strerror or err}") from None
        os.close(fd)
        self.tmp_path = Path(tmp)
        try:
            # a small chunk cache: on a full disk the close that must flush it then fits in the
            # space freed by truncating the temporary file (see _discard)
            self._file = h5py.File(tmp, "w", libver=("v108", "latest"), track_order=True,
                                   rdcc_nbytes=_CHUNK_CACHE_BYTES)
            _set_attrs(self._file, root_attrs(self.config_text, self.config_resolved))
            if self.system is not None:
                self.write_system(self.system)
        except OSError as err:
            self._discard()
            raise outputs.as_write_error(self.path, err) from None
        except BaseException:
            self._discard()
            raise
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> bool:
        if exc_type is not None:
            if isinstance(exc, outputs.Terminated):
                outputs.acknowledge_termination()  # the cleanup below must not be interrupted again
            self._discard()
            if _write_failure(exc):  # a full disk or an I/O error while writing
                raise outputs.as_write_error(self.path, exc) from None
            return False
        try:
            assert self._file is not None and self.tmp_path is not None
            self._file.flush()  # fails (full disk) while the file can still be closed cleanly
            self._file.close()
            self._file = None
            outputs.apply_default_mode(self.tmp_path)
            os.replace(self.tmp_path, self.path)
            self.tmp_path = None
        except (OSError, RuntimeError) as err:
            self._discard()
            if not _write_failure(err):
                raise
            raise outputs.as_write_error(self.path, err) from None
        except BaseException:
            self._discard()
            raise
        return False

    @staticmethod
    def _make_folder(folder: Path) -> list[Path]:
        """Create a missing output folder (and its missing parents); the ones created, deepest first."""
        missing = []
        for candidate in (folder, *folder.parents):
            if candidate.exists():
                if not candidate.is_dir():
                    raise UsageError(f"cannot create folder {folder}: {candidate} is a file, not a folder")
                break
            missing.append(candidate)
        for candidate in reversed(missing):
            try:
                candidate.mkdir()
            except OSError as err:
                OutputFile._rmdirs([c for c in missing if c.exists()])
                raise UsageError(f"cannot create folder {candidate}: {err.strerror or err}") from None
        return missing

    @staticmethod
    def _rmdirs(folders: list[Path]) -> None:
        for candidate in folders:  # deepest first; only if still empty
            try:
                candidate.rmdir()
            except OSError:
                return

    def _remove_created(self) -> None:
        """A failed run leaves no trace: remove the folders this file created."""
        self._rmdirs(self._created)
        self._created = []

    def _discard(self) -> None:
        """Close and delete the temporary file (never touches ``path``).

        The file is truncated first: after a write failed for want of space, HDF5 must still flush
        its caches to close the file, and a file it cannot close crashes the process at exit.
        """
        if self._file is not None and self.tmp_path is not None:
            try:
                os.truncate(self.tmp_path, 0)
            except OSError:
                pass
        if self._file is not None:
            try:
                self._file.close()
            except Exception:  # noqa: BLE001 - best effort while unwinding (a full disk fails here)
                pass
            self._file = None
        if self.tmp_path is not None:
            try:
                self.tmp_path.unlink(missing_ok=True)
            except OSError:
                pass
            self.tmp_path = None
        self._remove_created()

    @property
    def h5(self) -> h5py.File:
        """The open h5py file (only inside the ``with`` block)."""
        if self._file is None:
            raise RuntimeError("OutputFile is not open; use it as a context manager")
        return self._file


def root_attrs(config_text: str, config_resolved: str | None) -> dict[str, Any]:
    """The root attributes every single-run output starts with (version, config, creation time)."""
    return {
        "fpend_version": fpend.__version__,
        "config": config_text,
        "created": _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds"),
        **({"config_resolved": config_resolved} if config_resolved is not None else {}),
    }


def _write_failure(exc: BaseException | None) -> bool:
    """An OSError, or the RuntimeError h5py raises when HDF5 cannot flush (a full disk)."""
    if isinstance(exc, OSError):
        return True
    return isinstance(exc, RuntimeError) and "write failed" in str(exc)
