"""Ctrl-C and SIGTERM during `fpend sweep` (README.md, "Sweeps": "Interrupts and ``--resume``"):
they stop the sweep, but never inside a write to the file or the journal."""

from __future__ import annotations

import signal


class Signals:
    """Ctrl-C and SIGTERM stop the sweep, but never inside a write to the file: a signal that
    arrives while a point (or the layout) is being written takes effect right after it."""

    def __init__(self) -> None:
        self.depth = 0
        self.pending: str | None = None
        self._previous: dict[int, object] = {}
        self._critical = _Critical(self)

    def _handler(self, signum, frame) -> None:
        name = "SIGTERM" if signum == signal.SIGTERM else "Ctrl-C"
        if self.depth:
            self.pending = name
        else:
            raise KeyboardInterrupt(name)

    def __enter__(self) -> Signals:
        try:
            for sig in (signal.SIGINT, signal.SIGTERM):
                self._previous[sig] = signal.signal(sig, self._handler)
        except ValueError:  # not the main thread: leave signals alone
            pass
        return self

    def __exit__(self, *exc) -> bool:
        for sig, previous in self._previous.items():
            signal.signal(sig, previous)
        return False

    def critical(self) -> _Critical:
        """``with signals.critical():`` a block that a signal does not cut (it takes effect after)."""
        return self._critical


class _Critical:
    """The context of :meth:`Signals.critical` (one object, entered once a point)."""

    def __init__(self, signals: Signals) -> None:
        self.signals = signals

    def __enter__(self) -> None:
        self.signals.depth += 1

    def __exit__(self, *exc) -> bool:
        signals = self.signals
        signals.depth -= 1
        if not signals.depth and signals.pending:
            raise KeyboardInterrupt(signals.pending)
        return False
