"""The one place the HDF5 output layout is written and read (README.md, "Output layout (HDF5)").

Layout rules kept here: every coordinate dataset is named after its dimension and made an HDF5
dimension scale, every axis of every data variable has a scale attached, every dataset has a
``units`` attribute, attributes hold no booleans (stored as 0/1) and nothing complex is stored.
Files are written to a temporary file in the target folder and renamed into place on success.

One idea per module: :mod:`.values` (what may be stored, group names), :mod:`.trajectory`
(``/trajectory`` rows), :mod:`.groups` (the result groups), :mod:`.output_file` (the single-run
file, temp-then-rename), :mod:`.reading` (reading and checking files, input tables),
:mod:`.snapshot` (a run's output as plain arrays), :mod:`.memory` (a single-run output held in
memory, no file: what a sweep point writes into), :mod:`.sweep_file` (the sweep file) and
:mod:`.point_blocks` (writing one point's block of a sweep file's dataset). Every name is
re-exported here; no module outside this package knows the layout.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from fpend.lazy import lazy_attributes
from fpend.result import Streamed

from .groups import GroupWriters
from .output_file import OutputFile
from .streamed import STREAM_ROWS, StreamedGroup
from .trajectory import TrajectoryWriter
from .values import MODES, SWEEP, SYSTEM, TRAJECTORY

if TYPE_CHECKING:
    from .memory import MemoryOutput
    from .reading import FileContents, read_file, read_time_table
    from .snapshot import GroupSnapshot, Snapshot, Variable, read_snapshot, snapshot_of
    from .sweep_file import SweepFile

# reading files, in-memory outputs and sweep files are loaded on first use (docs/ARCHITECTURE.md,
# "Start-up"): a single run writes its file with the modules above
_LAZY = {
    "MemoryOutput": "memory",
    "FileContents": "reading",
    "read_file": "reading",
    "read_time_table": "reading",
    "GroupSnapshot": "snapshot",
    "Snapshot": "snapshot",
    "Variable": "snapshot",
    "read_snapshot": "snapshot",
    "snapshot_of": "snapshot",
    "SweepFile": "sweep_file",
}
__getattr__ = lazy_attributes(__name__, globals(), _LAZY)

__all__ = [
    "MODES",
    "SWEEP",
    "SYSTEM",
    "TRAJECTORY",
    "FileContents",
    "GroupSnapshot",
    "GroupWriters",
    "MemoryOutput",
    "OutputFile",
    "STREAM_ROWS",
    "Snapshot",
    "Streamed",
    "StreamedGroup",
    "SweepFile",
    "TrajectoryWriter",
    "Variable",
    "read_file",
    "read_snapshot",
    "read_time_table",
    "snapshot_of",
]
