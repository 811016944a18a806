"""A successful point's outcome sent as its layout and its values (docs/ARCHITECTURE.md, sweep/).

At every point of a sweep the outcome's structure is the same (the names of its groups,
datasets and attributes, their dims, dtypes, shapes and attributes, the coords, the texts);
only numbers change. :func:`encode_outcome` encodes a successful outcome so that its body's
meta pickle (:mod:`.transfer`) *is* its structure: the pickle of one call,
``outcome_of(layout, values, buffer 1, ..., buffer k)``, whose ``layout`` is a tree of plain
objects (names, dims, dataset attributes, dtype strings, shapes, coords, texts, struct codes)
and whose arguments after it are out-of-band buffers: ``values``, every number of the outcome's
fields and of the root's and groups' attributes (and the root's texts) packed by one struct
format; then each numeric dataset's bytes (the ``/system`` group of the point before,
:class:`fpend.hdf5.system_group.KeptGroup`, as its one buffer). The body's format is
:mod:`.transfer`'s, so every body decodes on its own (:func:`.transfer.decode`: the journal, a
resume, a journal written before this module), and it decodes to what :func:`.transfer.encode`
of the same outcome decodes to.

What is values and what is structure: a number of the outcome's fields (point, timers), each
text of its warnings, a Python or numpy ``float``/``int`` of the root's and groups' attributes
and a text of the root's attributes (the run's creation time, back end and warnings) is a value;
every array that is not a coord, not text and numeric is a buffer; everything else (dataset
attributes, texts of groups, coords, the number of warnings, the failure fields) is structure,
in the layout as it is. A value's place (its struct code, a text's length in bytes, a buffer's
dtype and shape) is structure.

The parent (:class:`Plans`) keeps, for a meta it has decoded and whose outcome fitted the
file's layout, a plan: where each value lies in the body. A body whose meta pickle and buffer
lengths are those bytes for bytes takes the plan route: its values are read at their known
offsets, with no unpickling, and written by the file's plan of the same layout
(:class:`fpend.hdf5.point_plan.PointPlan`, checked once against the file). Equal meta bytes
mean an equal layout (the unpickling of the same bytes), and the plan is a function of the
layout alone, so the route gives what decoding would give. Any other body (the first point, a
new layout, a failure, an outcome this module does not encode) is decoded as ever.
"""

from __future__ import annotations

import dataclasses
import io
import pickle
import struct
from typing import Any

from .transfer import _array, body_layout, body_pieces, decode_laid_out, encode
from .worker import PointOutcome

_TAG = "fpend-outcome"  # the layout's first item, with its version
_VERSION = 1
_COORD_BYTES = 64 << 10  # a coord is structure: an outcome with a larger one is encoded as ever
_INT64 = (-(1 << 63), (1 << 63) - 1)
_VALUE_FIELDS = ("point", "seconds", "cpu_seconds", "cpu_start", "solve_cpu_seconds")  # numbers of a PointOutcome
# the fields of a PointOutcome but its snapshot, each with whether it is a value (the warnings: texts)
_FIELD_KINDS = tuple((f.name, f.name in _VALUE_FIELDS) for f in dataclasses.fields(PointOutcome) if f.name != "snapshot")
_WARNINGS = [name for name, _ in _FIELD_KINDS].index("warnings")


class _NotPlanned(Exception):
    """An outcome this module does not encode (it goes as :func:`.transfer.encode` makes it)."""


class _Encoder:
    """The layout of one outcome as it is walked; its values (struct codes and numbers) and buffers."""

    def __init__(self) -> None:
        self.codes: list[str] = ["<"]
        self.values: list[Any] = []
        self.buffers: list[Any] = []

    def number(self, value: Any, text: bool = False) -> tuple:
        """A value's place: ``("v", index, kind)``, or ``("c", value)`` for what is structure."""
        kind = type(value)
        code = _CODES.get(kind)
        if code is None:
            if not (text and kind is str):
                return ("c", value)
            try:
                value = value.encode("utf-8")
            except UnicodeEncodeError:  # (a lone surrogate: kept as it is, in the layout)
                return ("c", value)
            code = (f"{len(value)}s", "s")
        elif kind is int and not _INT64[0] <= value <= _INT64[1]:
            return ("c", value)
        self.codes.append(code[0])
        self.values.append(value)
        return ("v", len(self.values) - 1, code[1])

    def attrs(self, attrs: dict[str, Any], texts: bool) -> tuple:
        return tuple((name, self.number(value, texts)) for name, value in attrs.items())

    def array(self, values: Any) -> tuple:
        """A dataset's values: its buffer ``("b", index, dtype, shape)``, or the array itself."""
        if type(values) is not _np.ndarray:
            raise _NotPlanned
        dtype = values.dtype
        if dtype.kind not in "biufc" or dtype.names is not None:
            return _fixed_array(values)
        if not values.flags.c_contiguous:  # (its values in C order: what a block of the file is made of)
            values = _np.ascontiguousarray(values)
        self.buffers.append(values)
        return ("b", len(self.buffers), dtype.str, values.shape)

    def group(self, name: str, group: Any) -> tuple:
        if type(group) is _KeptGroup and group._plain is None:
            layout = group._layout
            data = memoryview(group._data).cast("B")
            fixed = b"".join(data[offset : offset + size] for offset, size in layout.fixed_spans())
            self.buffers.append(group._data)
            return ("k", name, layout.encoded, fixed, self.attrs(group.attrs, False), len(self.buffers))
        if not isinstance(group, _GroupSnapshot):  # (a KeptGroup whose variables were made: as they are)
            raise _NotPlanned
        coords = []
        for cname, var in group.coords.items():
            values = var.values
            if type(var) is not _Variable or type(values) is not _np.ndarray or values.nbytes > _COORD_BYTES:
                raise _NotPlanned
            coords.append((cname, var.dims, var.attrs, _fixed_array(values)))
        variables = []
        for vname, var in group.variables.items():
            if type(var) is not _Variable:
                raise _NotPlanned
            variables.append((vname, var.dims, var.attrs, self.array(var.values)))
        return ("g", name, tuple(coords), tuple(variables), self.attrs(group.attrs, False))


_np: Any = None  # numpy, and the snapshot's classes: set by the first encode or read (imported lazily)
_Variable: Any = None
_GroupSnapshot: Any = None
_Snapshot: Any = None
_KeptGroup: Any = None


# a number's type -> (its struct code, its tag in the layout)
_CODES: dict[type, tuple[str, str]] = {float: ("d", "f"), int: ("q", "i")}


def _imports() -> None:
    global _np, _Variable, _GroupSnapshot, _Snapshot, _KeptGroup
    import numpy as np

    _CODES.update({np.float64: ("d", "F"), np.int64: ("q", "I")})

    from fpend.hdf5.snapshot import GroupSnapshot, Snapshot, Variable
    from fpend.hdf5.system_group import KeptGroup

    _np, _Variable, _GroupSnapshot, _Snapshot, _KeptGroup = np, Variable, GroupSnapshot, Snapshot, KeptGroup


def _fixed_array(values: Any) -> tuple:
    """An array that is structure, in the layout as ``("a", dtype, shape, its bytes)``."""
    dtype = values.dtype
    if dtype.kind not in "biufcUS" or dtype.names is not None or not values.flags.c_contiguous:
        raise _NotPlanned
    return ("a", dtype.str, values.shape, values.tobytes())


def _array_of(fixed: tuple) -> Any:
    """The array of :func:`_fixed_array` (read-only, over the layout's bytes)."""
    _, dtype, shape, data = fixed
    return _np.frombuffer(data, dtype=dtype).reshape(shape)


class _Call:
    """Pickles as ``outcome_of(layout, *buffers)``, the buffers out of band."""

    def __init__(self, layout: tuple, buffers: list[Any]) -> None:
        self.layout, self.buffers = layout, buffers

    def __reduce__(self):
        return outcome_of, (self.layout, *(pickle.PickleBuffer(b) for b in self.buffers))


def encode_outcome(outcome: PointOutcome) -> tuple[list[Any], int]:
    """The record body of ``outcome`` (pieces and length, as :func:`.transfer.encode` gives
    them): a successful outcome as its layout and its values (see the notes above), any other
    as :func:`.transfer.encode` makes it."""
    if _np is None:
        _imports()
    try:
        layout, buffers = _laid_out(outcome)
    except _NotPlanned:
        return encode(outcome)
    meta_buffers: list[Any] = []
    meta = pickle.dumps(_Call(layout, buffers), protocol=5, buffer_callback=meta_buffers.append)
    if len(meta_buffers) != len(buffers):  # an object of the layout went out of band: it would not be structure
        return encode(outcome)
    return body_pieces(meta, [b.raw() for b in meta_buffers])


def _laid_out(outcome: PointOutcome) -> tuple[tuple, list[Any]]:
    """(the layout, the buffers: values first) of a successful outcome; raises :class:`_NotPlanned`."""
    snapshot = outcome.snapshot
    if (type(outcome) is not PointOutcome or outcome.status != 0 or type(snapshot) is not _Snapshot
            or outcome.in_file):
        raise _NotPlanned
    encoder = _Encoder()
    number = encoder.number
    fields = [(name, number(getattr(outcome, name)) if value else ("c", getattr(outcome, name)))
              for name, value in _FIELD_KINDS]
    warnings = outcome.warnings
    if type(warnings) is tuple and all(type(text) is str for text in warnings):  # texts that vary with the point
        fields[_WARNINGS] = ("warnings", ("t", tuple(number(text, True) for text in warnings)))
    root = encoder.attrs(snapshot.attrs, True)
    groups = tuple(encoder.group(name, group) for name, group in snapshot.groups.items())
    values = struct.pack("".join(encoder.codes), *encoder.values)
    layout = (_TAG, _VERSION, tuple(encoder.codes[1:]), tuple(fields), root, groups)
    return layout, [values, *encoder.buffers]


def _value(place: tuple, numbers: tuple) -> Any:
    if place[0] == "c":
        return place[1]
    if place[0] == "t":  # a tuple of texts
        return tuple(_value(text, numbers) for text in place[1])
    _, index, tag = place
    value = numbers[index]
    if tag == "f" or tag == "i":
        return value
    if tag == "s":
        return value.decode("utf-8")
    return _np.float64(value) if tag == "F" else _np.int64(value)


def _attrs(places: tuple, numbers: tuple) -> dict[str, Any]:
    return {name: _value(place, numbers) for name, place in places}


def outcome_of(layout: tuple, values: Any, *buffers: Any) -> PointOutcome:
    """The outcome of a body :func:`encode_outcome` made (what unpickling its meta calls): the
    plain :class:`.worker.PointOutcome` and snapshot, each numeric dataset a view into its buffer."""
    from fpend.hdf5.system_group import group_of

    if _np is None:
        _imports()
    tag, version, codes, fields, root, groups = layout
    if tag != _TAG or version != _VERSION:
        raise ValueError(f"an outcome's layout of another version ({tag} {version})")
    numbers = struct.unpack_from("<" + "".join(codes), values)
    every = (values, *buffers)
    snapshot = _Snapshot(attrs=_attrs(root, numbers))
    for entry in groups:
        if entry[0] == "k":
            _, name, encoded, _, attrs, index = entry
            snapshot.groups[name] = group_of(encoded, every[index], _attrs(attrs, numbers))
            continue
        _, name, coords, variables, attrs = entry
        group = _GroupSnapshot(attrs=_attrs(attrs, numbers))
        for cname, dims, vattrs, fixed in coords:
            group.coords[cname] = _Variable(dims, _array_of(fixed), vattrs)
        for vname, dims, vattrs, place in variables:
            array = _array_of(place) if place[0] == "a" else _array(every[place[1]], place[2], place[3])
            group.variables[vname] = _Variable(dims, array, vattrs)
        snapshot.groups[name] = group
    kwargs = {name: _value(place, numbers) for name, place in fields}
    return PointOutcome(snapshot=snapshot, **kwargs)


class _Layout:
    """What the parent reads a layout as: unpickling a planned meta calls this instead of
    :func:`outcome_of` (:class:`_LayoutReader`)."""

    def __init__(self, layout: tuple, *buffers: Any) -> None:
        self.layout = layout


class _LayoutReader(pickle.Unpickler):
    def find_class(self, module: str, name: str) -> Any:
        if module == __name__ and name == "outcome_of":
            return _Layout
        return super().find_class(module, name)


_MARK = b"outcome_of"  # in the first bytes of a planned meta (the global it calls)
_PLANS_KEPT = 8


class _Plan:
    """A layout as the parent reads its bodies: the places of the outcome's numbers, the
    buffers' lengths, and the file's plan (:class:`fpend.hdf5.point_plan.PointPlan`)."""

    def __init__(self, meta: bytes, spans: list, numbers: struct.Struct, fields: tuple, file_plan: Any) -> None:
        self.meta, self.spans, self.numbers, self.fields, self.file = meta, spans, numbers, fields, file_plan

    def outcome(self, values: Any) -> PointOutcome:
        """The outcome of a body of this layout, but for its snapshot (None: the file's plan writes it)."""
        numbers = self.numbers.unpack_from(values)
        return PointOutcome(snapshot=None, **{name: _value(place, numbers) for name, place in self.fields})


class Plans:
    """The parent's plans of the layouts it has read (at most ``_PLANS_KEPT``; see the notes
    above), for one sweep file: a layout's plan is made when a body of it comes a second time
    (a layout that comes once, such as a worker's first point, costs only the keeping of its
    bytes), and only once the file has its layout."""

    def __init__(self, sweep_file: Any) -> None:
        self.file = sweep_file
        # (meta, spans, plan): plan None for a layout that has none, _SEEN for one seen once
        self._plans: list[list] = []

    def _entry(self, meta: memoryview, spans: list) -> list | None:
        size = meta.nbytes
        mine = None
        for entry in self._plans:
            if len(entry[0]) == size and entry[1] == spans:
                if mine is None:
                    mine = meta.tobytes()  # (bytes compare at memory speed, a memoryview item by item)
                if entry[0] == mine:
                    return entry
        return None

    def read(self, body: bytes | memoryview) -> tuple[PointOutcome, tuple, _Plan | None, list | None]:
        """(outcome, the body's layout, its plan, its buffers) of a body of the sweep: by the plan
        of its layout when there is one (the outcome without its snapshot, which the plan writes
        from the buffers), else decoded (:func:`.transfer.decode_laid_out`; its layout noted,
        :meth:`learn`). Call only once the file has its layout."""
        laid_out = body_layout(body)
        meta, spans, _ = laid_out
        plan = self.match(meta, spans)
        if plan is not None:
            view = memoryview(body).cast("B")
            buffers = [view[pos : pos + length] for pos, length, _ in spans]
            return plan.outcome(buffers[0]), laid_out, plan, buffers
        outcome, laid_out = decode_laid_out(body, laid_out)
        if outcome.status == 0:
            self.learn(meta, spans)
        return outcome, laid_out, None, None

    def match(self, meta: memoryview, spans: list) -> _Plan | None:
        """The plan of a body whose meta pickle and buffers are ``meta`` and ``spans`` (as
        :func:`.transfer.body_layout` reads them), or None."""
        entry = self._entry(meta, spans)
        return None if entry is None or entry[2] is _SEEN else entry[2]

    def learn(self, meta: memoryview, spans: list) -> None:
        """Note this body's layout; the second time, make its plan when it is a layout of
        :func:`encode_outcome` that fits the file's layout (else keep that it has none). Call
        only once the file has its layout."""
        entry = self._entry(meta, spans)
        if entry is None:
            if len(self._plans) >= _PLANS_KEPT:
                del self._plans[0]
            self._plans.append([meta.tobytes(), list(spans), _SEEN])
            return
        if entry[2] is not _SEEN:
            return
        entry[2] = None
        if _MARK in bytes(meta[:96]) and not any(left_out for _, _, left_out in spans):
            read = _LayoutReader(io.BytesIO(meta), buffers=[b""] * len(spans)).load()
            if type(read) is _Layout:
                entry[2] = _plan_of(entry[0], spans, read.layout, self.file)


_SEEN = object()  # a layout seen once (Plans)


def _plan_of(meta: bytes, spans: list, layout: tuple, sweep_file: Any) -> _Plan | None:
    """The plan of ``layout`` for ``sweep_file`` (None when the layout's outcome does not fit it)."""
    from fpend.hdf5.point_plan import InBuffer, plan_point

    if _np is None:
        _imports()
    tag, version, codes, fields, root, groups = layout
    if tag != _TAG or version != _VERSION:
        return None
    offsets = []
    position = 0
    for code in codes:
        offsets.append(position)
        position += struct.calcsize("<" + code)
    if spans[0][1] != position:
        return None
    extents = []  # (buffer, end) of every place in a buffer: within the buffer's length

    def place(entry: tuple) -> Any:
        if entry[0] == "c":
            return entry[1]
        _, index, kind = entry
        size = struct.calcsize("<" + codes[index])
        if kind == "s":
            return InBuffer(0, offsets[index], size, "text")
        if kind in "fi":
            return InBuffer(0, offsets[index], size, "float" if kind == "f" else "int")
        return InBuffer(0, offsets[index], size, "scalar", "<f8" if kind == "F" else "<i8")

    def attrs(entries: tuple) -> dict[str, Any]:
        return {name: place(entry) for name, entry in entries}

    template = _Snapshot(attrs=attrs(root))
    for entry in groups:
        if entry[0] == "k":
            _, name, encoded, fixed, group_attrs, index = entry
            group = _GroupSnapshot(attrs=attrs(group_attrs))
            cursor = 0
            for coord, vname, dims, vattrs, dtype, shape, offset in pickle.loads(encoded):
                size = int(_np.prod(shape, dtype=_np.int64)) * dtype.itemsize
                if coord or dtype.kind not in "biufc":  # fixed by the layout: its bytes are in it
                    values = _np.frombuffer(fixed[cursor : cursor + size], dtype=dtype).reshape(shape)
                    cursor += size
                else:
                    values = InBuffer(index, offset, size, "array", dtype, shape)
                    extents.append((index, offset + size))
                (group.coords if coord else group.variables)[vname] = _Variable(dims, values, vattrs)
        else:
            _, name, coords, variables, group_attrs = entry
            group = _GroupSnapshot(attrs=attrs(group_attrs))
            for cname, dims, vattrs, fixed_array in coords:
                group.coords[cname] = _Variable(dims, _array_of(fixed_array), vattrs)
            for vname, dims, vattrs, entry_place in variables:
                if entry_place[0] == "a":
                    values = _array_of(entry_place)
                else:
                    _, index, dtype, shape = entry_place
                    size = int(_np.prod(shape, dtype=_np.int64)) * _np.dtype(dtype).itemsize
                    if spans[index][1] != size:
                        return None
                    values = InBuffer(index, 0, size, "array", dtype, shape)
                group.variables[vname] = _Variable(dims, values, vattrs)
        template.groups[name] = group
    if any(index >= len(spans) or end > spans[index][1] for index, end in extents):
        return None
    message = dict(fields).get("message", ("c", ""))
    if message[0] != "c" or dict(fields).get("status") != ("c", 0):
        return None
    file_plan = plan_point(sweep_file, template, message[1])
    if file_plan is None:
        return None
    return _Plan(meta, list(spans), struct.Struct("<" + "".join(codes)), fields, file_plan)
