"""The point commands a sweep can run: name -> the :mod:`fpend.api` function and its checks.

A point command is any API function ``f(run, output) -> Summary`` that writes one single-run file;
the sweep stores every group and dataset of that file with the swept dims first. A new command
(``stability``, for instance) plugs in with one :func:`register` call, here or next to its API
function; nothing else in the sweep machinery names commands.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass


@dataclass(frozen=True)
class PointCommand:
    """``api_function``: the name of the function in :mod:`fpend.api`; ``check(run)`` raises the
    ConfigError the run would raise before solving (so that bad points are refused up front);
    ``estimate_bytes(run)`` the size of one point's output (for the up-front size limit). Both
    get a :class:`.worker.PointChecks` (``loaded``, ``config`` and ``model``, the model assembled
    when first read: a check that can answer from the config leaves it unassembled)."""

    name: str
    api_function: str
    check: Callable | None = None
    estimate_bytes: Callable | None = None


POINT_COMMANDS: dict[str, PointCommand] = {}


def register(command: PointCommand) -> None:
    POINT_COMMANDS[command.name] = command


def _output_samples(run) -> int:
    solve = run.config.solve
    return int(solve.t_end / solve.output_step + 1e-9) + 1


def _pendula(run) -> int:
    """The model's pendula (``Model.n``), read off the config: an estimate needs no model."""
    return run.config.system.pendula


def _api_check(name: str) -> Callable:
    """The check that calls ``fpend.api.<name>``: the single run's own refusals before its file,
    the same function (imported when first called: fpend.api is not needed to list commands)."""

    def check(run) -> None:
        from fpend import api

        getattr(api, name)(run)

    check.__name__ = f"check_{name}"
    return check


def _simulate_bytes(run) -> int:
    nt, n = _output_samples(run), _pendula(run)
    series = 2 * n * nt if run.config.solve.backend == "series" else 0
    return 8 * (nt + 2 * nt * n + series)


def _modes_bytes(run) -> int:
    n = _pendula(run)
    return 8 * (n * n + 8 * n)


def _surface_bytes(run) -> int:
    return 16 * _output_samples(run) * len(run.config.surface.alpha_values())


register(PointCommand("simulate", "simulate", _api_check("simulate_checks"), _simulate_bytes))
register(PointCommand("modes", "modes", _api_check("modes_checks"), _modes_bytes))
register(PointCommand("surface", "surface", _api_check("surface_checks"), _surface_bytes))


def _stability_bytes(run) -> int:
    return 8 * (3 * 4 * _pendula(run) + 16)  # 2n multipliers (more with memory states), three datasets


register(PointCommand("stability", "stability", _api_check("stability_checks"), _stability_bytes))
