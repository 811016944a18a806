"""Shared pytest setup.

The `slow` marker tags long runs (minutes). They are skipped by default; run them with
`pytest --runslow` (or select them explicitly with `-m slow`).
"""

from __future__ import annotations

import pytest


def pytest_addoption(parser):
    parser.addoption("--runslow", action="store_true", default=False, help="also run tests marked slow")


def pytest_configure(config):
    config.addinivalue_line(
        "markers", "slow: long-running check (minutes); skipped unless --runslow or -m slow"
    )


def pytest_collection_modifyitems(config, items):
    if config.getoption("--runslow") or "slow" in (config.getoption("-m") or ""):
        return
    skip = pytest.mark.skip(reason="slow: run with --runslow")
    for item in items:
        if "slow" in item.keywords:
            item.add_marker(skip)


@pytest.fixture
def slots(monkeypatch):
    """Shared slots in this process, as a local pool's worker has them (``fpend.sweep.worker._slots``)."""
    import multiprocessing

    from fpend.sweep import transfer, worker

    shared = transfer.SharedSlots(multiprocessing.get_context("spawn"))
    shared.offer(400 << 10, 8)
    monkeypatch.setattr(worker, "_slots", shared)
    yield shared
    shared.close()
