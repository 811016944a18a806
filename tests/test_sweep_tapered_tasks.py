"""How a sweep's points are grouped into executor tasks (fpend/sweep/executors.py ``tapered``,
``points_per_task``): every point once, in order, in tasks of up to ``_MAX_POINTS_PER_TASK``
while many are left and smaller ones towards the end; and the grouping never changes the file
(tasks of 8, 4 and single points give the same bits on 1 and 2 workers)."""

from __future__ import annotations

import pytest
from test_sweep import CHAIN, DIVERGENT, datasets_and_attrs

from fpend.sweep import executors, spec
from fpend.sweep.runner import SweepRequest, run_sweep


def _sizes(todo: int, workers: int) -> list[int]:
    return [len(batch) for batch in executors.tapered(iter(range(todo)), todo, workers)]


@pytest.mark.parametrize("todo", [0, 1, 5, 16, 63, 64, 75, 200, 1001])
@pytest.mark.parametrize("workers", [1, 2, 3, 8])
def test_tapered_tasks_cover_every_point_once_in_order(todo, workers):
    batches = list(executors.tapered(iter(range(todo)), todo, workers))
    assert [p for batch in batches for p in batch] == list(range(todo))
    largest = executors.points_per_task(todo, workers)
    sizes = [len(b) for b in batches]
    assert all(1 <= s <= largest for s in sizes)
    assert sizes == sorted(sizes, reverse=True)  # never larger than the one before: the tail tapers
    left = todo
    for size in sizes:  # each task at most 1/_TAIL_TASKS_PER_WORKER of what is left per worker, or one point
        assert size == 1 or size <= left // (executors._TAIL_TASKS_PER_WORKER * workers)
        left -= size


def test_a_long_sweep_goes_in_tasks_of_eight_and_ends_in_single_points():
    assert executors._MAX_POINTS_PER_TASK == 8
    sizes = _sizes(200, 2)
    assert sizes[:8] == [8] * 8 and sizes[-2:] == [1, 1]
    assert sum(s == 8 for s in sizes) >= 20  # most points still go 8 at a time
    assert _sizes(7, 1) == [1] * 7  # a short sweep: one by one
    # fewer round trips than tasks of 4 (the previous largest task)
    assert len(_sizes(200, 2)) < 200 // 4


@pytest.mark.parametrize("workers", [1, 2])
def test_the_grouping_of_points_into_tasks_leaves_the_file_alone(tmp_path, monkeypatch, workers):
    (tmp_path / "chain.toml").write_text(CHAIN)
    (tmp_path / "div.toml").write_text(DIVERGENT)
    cases = [
        ("chain.toml", [spec.grid_dim("element.0.stiffness=1.0:3.0:130")]),
        # the softer springs diverge (status 3): failures among successes inside tasks of several points
        ("div.toml", [spec.grid_dim("element.0.cubic=-1.0:0.5:129")]),
    ]
    for config, dims in cases:
        count = spec.make_grid(dims).size
        files = {}
        for largest in (8, 4, 1):
            monkeypatch.setattr(executors, "_MAX_POINTS_PER_TASK", largest)
            assert executors.points_per_task(count, workers) == largest  # the sweep is long enough for it
            out = tmp_path / f"{config}.{largest}.h5"
            summary = run_sweep(SweepRequest(tmp_path / config, dims, workers=workers, output=out))
            assert summary.ran == count
            files[largest] = datasets_and_attrs(out, ("solve_seconds",))
            if config == "div.toml":
                assert 10 < summary.failures.get(3, 0) < count - 10 and set(summary.failures) == {3}
        assert files[8] == files[4] == files[1], config
