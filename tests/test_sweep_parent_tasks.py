"""The sweep parent's work per executor task (fpend/sweep/runner.py ``_Collector.add_task``,
fpend/sweep/journal.py ``Journal.append_many``, fpend/sweep/executors.py ``LocalExecutor.run``):
a task's points written step by step give the file that point-by-point writing gives, their
journal records are the bytes of one append after the other, the pool's tasks go out in bursts
within the documented bound, and a failure done before the file has its layout gets the fill
values like every other failure (its bits do not depend on the order the points came in)."""

from __future__ import annotations

import threading
from concurrent.futures import Future

import h5py
import numpy as np
from test_sweep import CHAIN, DIVERGENT, datasets_and_attrs

from fpend.sweep import executors, runner, spec
from fpend.sweep.journal import Journal
from fpend.sweep.runner import SweepRequest, run_sweep
from fpend.sweep.worker import PointTask, run_point


def test_records_of_a_task_are_the_bytes_of_one_append_after_the_other(tmp_path):
    outcomes = [run_point(PointTask(p, DIVERGENT, "div.toml", (f"element.0.cubic={c}",), "simulate"))
                for p, c in enumerate((0.0, -1.0, 0.5))]
    assert [o.status for o in outcomes] == [0, 3, 0]
    one, many = Journal(tmp_path / "one.journal", "k"), Journal(tmp_path / "many.journal", "k")
    one.open(fresh=True)
    many.open(fresh=True)
    for outcome in outcomes:
        one.append(outcome)
    many.append_many([(outcome, None, ()) for outcome in outcomes])
    many.append_many([])  # nothing: no bytes
    one.close()
    many.close()
    assert (tmp_path / "one.journal").read_bytes() == (tmp_path / "many.journal").read_bytes()
    back = list(Journal(tmp_path / "many.journal", "k").records())
    assert [(o.point, o.status, o.message) for o in back] == [(o.point, o.status, o.message) for o in outcomes]


def test_a_task_written_step_by_step_gives_the_file_of_points_written_one_by_one(tmp_path, monkeypatch):
    long = CHAIN.replace("t_end = 0.25", "t_end = 20.0").replace("dt = 0.01", "dt = 1e-3").replace(
        "output_dt = 0.05", "output_dt = 1e-3")  # time series of 313 KiB a point: written first, left out
    (tmp_path / "long.toml").write_text(long)
    dims = [spec.values_dim("element.0.stiffness=1.0,2.0,3.0,4.0,5.0,6.0,7.0,8.0")]
    monkeypatch.setattr(executors, "_TASKS_PER_WORKER", 2)  # tasks of 4 points on one worker
    summary = run_sweep(SweepRequest(tmp_path / "long.toml", dims, workers=1, output=tmp_path / "tasks.h5"))
    assert summary.failures == {} and summary.timing["shared_points"] == 8

    def one_by_one(self, batch, slots=None):
        for packed in batch:
            self.add(packed.unpack(slots), packed=packed, slots=slots)

    monkeypatch.setattr(runner._Collector, "add_task", one_by_one)
    run_sweep(SweepRequest(tmp_path / "long.toml", dims, workers=1, output=tmp_path / "points.h5"))
    wall_times = ("solve_seconds",)
    assert datasets_and_attrs(tmp_path / "tasks.h5", wall_times) == datasets_and_attrs(tmp_path / "points.h5", wall_times)


def test_a_failure_before_the_layout_gets_the_fill_values(tmp_path):
    (tmp_path / "div.toml").write_text(DIVERGENT)
    files = {}
    for name, values in (("first", "-1.0,0.0,0.5"), ("second", "0.0,-1.0,0.5")):  # the failure before / after the layout
        dims = [spec.values_dim(f"element.0.cubic={values}")]
        summary = run_sweep(SweepRequest(tmp_path / "div.toml", dims, workers=1, output=tmp_path / f"{name}.h5"))
        assert summary.failures == {3: 1}
        files[name] = tmp_path / f"{name}.h5"
    with h5py.File(files["first"], "r") as a, h5py.File(files["second"], "r") as b:
        assert a["sweep/status"][()].tolist() == [3, 0, 0] and b["sweep/status"][()].tolist() == [0, 3, 0]
        checked = 0
        for group in ("system", "trajectory", "sweep"):
            for name, ds in a[group].items():
                if ds.is_scale or name in ("status", "message") or name in a[group].attrs.get("dims", ()):
                    continue
                mine, theirs = ds[0], b[group][name][1]  # the failed point of each sweep
                assert np.asarray(mine).tobytes() == np.asarray(theirs).tobytes(), f"{group}/{name}"
                if ds.dtype.kind == "f":
                    assert np.isnan(mine).all(), f"{group}/{name}"
                    checked += 1
        assert checked >= 5


class _Pool:
    """A stand-in for the process pool: a thread finishes the submitted tasks in order, and the
    most tasks out at once (submitted, not yet finished) is kept."""

    def __init__(self) -> None:
        self.lock = threading.Condition()
        self.queue: list[tuple[Future, object]] = []
        self.out = 0
        self.most = 0
        self.thread = threading.Thread(target=self._finish, daemon=True)
        self.thread.start()

    def submit(self, function, task):
        future: Future = Future()
        with self.lock:
            self.out += 1
            self.most = max(self.most, self.out)
            self.queue.append((future, function(task)))
            self.lock.notify()
        return future

    def _finish(self) -> None:
        while True:
            with self.lock:
                while not self.queue:
                    self.lock.wait()
                future, result = self.queue.pop(0)
                self.out -= 1
            future.set_result(result)


def test_the_local_pool_hands_tasks_over_in_bursts_within_its_bound():
    for workers, window in ((1, 2), (2, 4), (3, 9)):
        executor = executors.LocalExecutor(workers)
        pool = executor._pool = _Pool()
        seen = list(executor.run(range(40), window, function=lambda task: task * 10))
        assert sorted(seen) == [10 * t for t in range(40)]  # every task once
        assert 1 <= pool.most <= window + window // workers - 1  # the bound the runner's shared slots are offered for
        executor._pool = None
