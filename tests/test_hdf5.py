"""Tests of the HDF5 layout (fpend.hdf5) and the result dataclasses."""

from __future__ import annotations

from pathlib import Path

import h5py
import numpy as np
import pytest
import xarray as xr

import fpend
from fpend.errors import UsageError
from fpend.hdf5 import OutputFile, read_file
from fpend.result import ModeQuantity, Modes, Trajectory, normalize_shapes

CONFIG = 'title = "test run"\n\n[system]\npendula = 3\n'


def _trajectory(nt: int = 30, n: int = 3) -> Trajectory:
    rng = np.random.default_rng(1)
    return Trajectory(
        time=np.arange(nt) * 0.01,
        angle=rng.standard_normal((nt, n)),
        angular_velocity=rng.standard_normal((nt, n)),
    )


def _modes(n: int = 3) -> Modes:
    rng = np.random.default_rng(2)
    return Modes(
        frequency=np.sort(rng.uniform(1, 5, n)),
        shape=normalize_shapes(rng.standard_normal((n, n))),
        extra={
            "decay_rate": ModeQuantity(rng.uniform(0, 1, n), "1/s", "modal decay rate"),
            "damping_ratio": ModeQuantity(rng.uniform(0, 1, n), "1", "damping ratio"),
        },
    )


def _write_full(path: Path) -> tuple[Trajectory, Modes]:
    traj, modes = _trajectory(), _modes()
    with OutputFile(path, CONFIG) as out:
        writer = out.trajectory_writer(3, chunk_rows=8)
        for a, b in [(0, 7), (7, 7), (7, 20), (20, 21), (21, 30)]:  # includes an empty block
            writer.append(traj.time[a:b], traj.angle[a:b], traj.angular_velocity[a:b])
        assert writer.rows == 30
        out.write_modes(modes)
        out.set_attrs(backend="timestep", solve_seconds=0.25, converged=True, flags=[True, False])
    return traj, modes


def _walk(f: h5py.File) -> list[tuple[str, h5py.HLObject]]:
    items: list[tuple[str, h5py.HLObject]] = [("/", f)]
    f.visititems(lambda name, obj: items.append((name, obj)))
    return items


def test_round_trip(tmp_path: Path) -> None:
    path = tmp_path / "run.h5"
    traj, modes = _write_full(path)
    got = read_file(path)
    assert got.trajectory is not None and got.modes is not None
    np.testing.assert_array_equal(got.trajectory.time, traj.time)
    np.testing.assert_array_equal(got.trajectory.angle, traj.angle)
    np.testing.assert_array_equal(got.trajectory.angular_velocity, traj.angular_velocity)
    np.testing.assert_allclose(got.modes.frequency, modes.frequency)
    np.testing.assert_allclose(got.modes.shape, modes.shape, atol=1e-15)
    assert set(got.modes.extra) == {"decay_rate", "damping_ratio"}
    for name, q in modes.extra.items():
        np.testing.assert_array_equal(got.modes.extra[name].values, q.values)
        assert got.modes.extra[name].units == q.units
        assert got.modes.extra[name].description == q.description
    assert got.attrs["fpend_version"] == fpend.__version__
    assert got.attrs["config"] == CONFIG
    assert got.attrs["backend"] == "timestep"
    assert got.attrs["solve_seconds"] == 0.25
    assert got.attrs["converged"] == 1
    assert "T" in got.attrs["created"] and got.attrs["created"].endswith("+00:00")
    assert got.groups == {}


def test_xarray_view(tmp_path: Path) -> None:
    path = tmp_path / "run.h5"
    traj, modes = _write_full(path)
    with xr.open_dataset(path, group="trajectory", engine="h5netcdf") as ds:
        assert set(ds.dims) == {"time", "pendulum"}
        assert ds.sizes["time"] == 30 and ds.sizes["pendulum"] == 3
        assert ds["angle"].dims == ("time", "pendulum")
        assert ds["angular_velocity"].dims == ("time", "pendulum")
        np.testing.assert_array_equal(ds["pendulum"].values, [1, 2, 3])
        np.testing.assert_array_equal(ds["angle"].values, traj.angle)
        assert ds["angle"].attrs["units"] == "rad"
        assert ds["angular_velocity"].attrs["units"] == "rad/s"
        assert ds["time"].attrs["units"] == "s"
    with xr.open_dataset(path, group="modes", engine="h5netcdf") as ds:
        assert set(ds.dims) == {"mode", "pendulum"}
        assert ds["shape"].dims == ("mode", "pendulum")
        assert ds["decay_rate"].dims == ("mode",)
        assert ds["frequency"].attrs["units"] == "rad/s"
        np.testing.assert_array_equal(ds["mode"].values, [1, 2, 3])
    with xr.open_dataset(path, engine="h5netcdf") as ds:
        assert {"fpend_version", "config", "created", "backend", "solve_seconds"} <= set(ds.attrs)


def test_layout_rules(tmp_path: Path) -> None:
    path = tmp_path / "run.h5"
    _write_full(path)
    with h5py.File(path, "r") as f:
        for name, obj in _walk(f):
            if isinstance(obj, h5py.Dataset):
                assert "units" in obj.attrs, name
                assert obj.dtype.kind not in "cb", name
                if obj.is_scale:  # a coordinate: a scale named after its dimension
                    assert obj.attrs["NAME"].decode() == name.rsplit("/", 1)[-1], name
                else:
                    for axis, dim in enumerate(obj.dims):
                        assert len(dim) == 1, f"{name} axis {axis} has no scale"
            for key, value in obj.attrs.items():
                assert not isinstance(value, (bool, np.bool_)), f"{name}@{key}"
                if isinstance(value, np.ndarray):
                    assert value.dtype.kind not in "bc", f"{name}@{key}"
        t = f["trajectory/time"]
        a = f["trajectory/angle"]
        assert t.maxshape == (None,) and a.maxshape == (None, 3)
        assert t.chunks is not None and a.chunks is not None
        assert t.is_scale and f["trajectory/pendulum"].is_scale and f["modes/mode"].is_scale
        np.testing.assert_array_equal(f.attrs["flags"], [1, 0])


def test_shapes_normalized_on_write(tmp_path: Path) -> None:
    path = tmp_path / "m.h5"
    with OutputFile(path, "") as out:
        out.write_modes(Modes(np.array([1.0, 2.0]), np.array([[-2.0, 0.0], [0.0, -3.0]])))
    np.testing.assert_allclose(read_file(path).modes.shape, np.eye(2))


def test_normalize_shapes() -> None:
    s = normalize_shapes(np.array([[1e-20, -3.0, 4.0], [0.0, 0.0, -2.0]]))
    np.testing.assert_allclose(np.linalg.norm(s, axis=1), 1.0)
    np.testing.assert_allclose(s[0], [-2e-21, 0.6, -0.8])
    np.testing.assert_allclose(s[1], [0.0, 0.0, 1.0])


def test_write_trajectory_and_group(tmp_path: Path) -> None:
    path = tmp_path / "g.h5"
    traj = _trajectory(nt=5, n=2)
    alpha, time = np.linspace(0.1, 0.9, 4), np.linspace(0, 1, 6)
    field = np.outer(alpha, time)
    with OutputFile(path, "") as out:
        out.write_trajectory(traj)
        out.write_group(
            "creep",
            coords={"alpha": (alpha, "1"), "time": (time, "s")},
            data_vars={"angle": (("alpha", "time"), field, "rad", {"long_name": "angle"})},
            attrs={"note": "x", "exact": False},
        )
    got = read_file(path)
    np.testing.assert_array_equal(got.trajectory.angle, traj.angle)
    assert set(got.groups["creep"]) == {"alpha", "time", "angle"}
    np.testing.assert_array_equal(got.groups["creep"]["angle"], field)
    assert got.group_dims["creep"]["angle"] == ("alpha", "time")
    assert got.group_units["creep"] == {"alpha": "1", "time": "s", "angle": "rad"}
    with xr.open_dataset(path, group="creep", engine="h5netcdf") as ds:
        assert ds["angle"].dims == ("alpha", "time")
        assert ds.attrs["exact"] == 0


def test_refusals(tmp_path: Path) -> None:
    path = tmp_path / "bad.h5"
    with pytest.raises(TypeError, match="complex"):
        with OutputFile(path, "") as out:
            out.set_attrs(z=1j)
    with pytest.raises(TypeError, match="complex"):
        with OutputFile(path, "") as out:
            out.write_group("g", {"x": (np.arange(2), "1")}, {"v": (("x",), np.ones(2) * 1j, "1")})
    with pytest.raises(ValueError, match="no coord"):
        with OutputFile(path, "") as out:
            out.write_group("g", {"x": (np.arange(2), "1")}, {"v": (("y",), np.ones(2), "1")})
    with pytest.raises(ValueError, match="shape"):
        with OutputFile(path, "") as out:
            out.trajectory_writer(2).append(np.zeros(3), np.zeros((3, 3)), np.zeros((3, 2)))
    assert list(tmp_path.iterdir()) == []


def test_temporary_file_in_same_folder(tmp_path: Path) -> None:
    path = tmp_path / "run.h5"
    with OutputFile(path, "") as out:
        assert not path.exists()
        names = [p.name for p in tmp_path.iterdir()]
        assert len(names) == 1 and names[0].startswith(".run.h5.tmp-")
        assert out.tmp_path is not None and out.tmp_path.parent == tmp_path
    assert [p.name for p in tmp_path.iterdir()] == ["run.h5"]


@pytest.mark.parametrize("exc", [RuntimeError, KeyboardInterrupt])
def test_failure_keeps_existing_file(tmp_path: Path, exc: type[BaseException]) -> None:
    path = tmp_path / "run.h5"
    _write_full(path)
    before = path.read_bytes()
    with pytest.raises(exc):
        with OutputFile(path, "other") as out:
            writer = out.trajectory_writer(3)
            writer.append(np.zeros(4), np.ones((4, 3)), np.ones((4, 3)))
            out.set_attrs(backend="modal")
            raise exc("boom")
    assert path.read_bytes() == before
    assert [p.name for p in tmp_path.iterdir()] == ["run.h5"]


@pytest.mark.parametrize("exc", [RuntimeError, KeyboardInterrupt])
def test_failure_without_existing_file(tmp_path: Path, exc: type[BaseException]) -> None:
    with pytest.raises(exc):
        with OutputFile(tmp_path / "new.h5", ""):
            raise exc()
    assert list(tmp_path.iterdir()) == []


def test_read_errors(tmp_path: Path) -> None:
    with pytest.raises(UsageError, match="no such file"):
        read_file(tmp_path / "missing.h5")
    text = tmp_path / "text.h5"
    text.write_text("not hdf5")
    with pytest.raises(UsageError, match="not an HDF5 file"):
        read_file(text)
    foreign = tmp_path / "foreign.h5"
    with h5py.File(foreign, "w") as f:
        f["x"] = np.arange(3)
    with pytest.raises(UsageError, match="not an fpend output file") as info:
        read_file(foreign)
    assert "\n" not in str(info.value)
    with pytest.raises(UsageError):
        read_file(tmp_path)


def test_large_config_attribute(tmp_path: Path) -> None:
    text = "# " + "x" * 200_000 + "\n"
    path = tmp_path / "big.h5"
    with OutputFile(path, text):
        pass
    assert read_file(path).attrs["config"] == text


def test_max_time_samples(tmp_path: Path) -> None:
    path = tmp_path / "run.h5"
    traj, _ = _write_full(path)
    got = read_file(path, max_time_samples=10)
    assert got.trajectory.time.shape[0] <= 10
    np.testing.assert_array_equal(got.trajectory.time, traj.time[:: 3])
