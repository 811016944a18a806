"""When the cyclic garbage collector runs in an `fpend` command-line process (docs/ARCHITECTURE.md,
"Start-up"); the library (:mod:`fpend.api`) leaves the collector alone.

A command's start-up imports numpy, h5py, pydantic, typer and fpend: some 40,000 objects the
collector tracks (modules, functions, classes, schemas), nearly all alive to the end of the
process. The collector cannot free them, yet walks them again and again: during the imports (about
a hundred collections of the young generations, each object seen twice before it is old) and at
interpreter exit, where the finalization collects every generation while it tears the modules
down. On the shipped three-pendulum config that was about 0.07 s of a 0.46 s command
(benchmarks/README.md).

So the command line

1. pauses the collector from the start of ``main`` to the start of the command's work
   (:func:`pause_for_startup`, :func:`resume_after_startup`: ``cli._reported`` calls it, after the
   command's modules are imported and before the config is read);
2. then moves everything alive into the permanent generation (``gc.freeze``), which later
   collections skip, and collects again as usual: the run itself (the solve, plots, sweeps) makes
   and frees its garbage under the default collector;
3. freezes again when the command has returned (:func:`freeze_for_exit`), so the interpreter's
   finalization does not walk the whole heap once more. Objects alive then are left to the
   operating system, as Python's own documentation allows for objects alive at exit; every file
   fpend writes is closed (and renamed into place) before the command returns.

Garbage made during the paused start-up (imports make almost none) stays frozen, not freed.
"""

from __future__ import annotations

import gc

_paused = False  # True while pause_for_startup's pause lasts


def pause_for_startup() -> None:
    """Stop automatic collections until :func:`resume_after_startup` (if the collector is on)."""
    global _paused
    if gc.isenabled():
        gc.disable()
        _paused = True


def resume_after_startup() -> None:
    """Freeze what start-up made and collect automatically again; nothing when no pause is on
    (the library used from Python, tests driving the typer app, a second call)."""
    global _paused
    if _paused:
        _paused = False
        gc.freeze()
        gc.enable()


def freeze_for_exit() -> None:
    """The command has returned: leave what is alive out of the interpreter's final collections."""
    resume_after_startup()  # a command that never reached its work (--help, a usage error)
    gc.freeze()
