"""The HDF5 contract of the trim stage: layout, units, named dimensions in xarray, atomic writes."""

import h5py
import numpy as np
import pytest
import xarray as xr
from conftest import SMALL_F16

from schedgen.errors import ScheduleFileError
from schedgen.run import pipeline
from schedgen.schedule.file import atomic_new_file, read_envelope


@pytest.fixture(scope="module")
def trimmed(tmp_path_factory):
    cfg = pipeline.parse_config(SMALL_F16)
    env = pipeline.trim_envelope(cfg)
    path = tmp_path_factory.mktemp("sched") / "f16.h5"
    pipeline.write_trim(env, path)
    return cfg, env, path


def test_root_layout_and_provenance(trimmed):
    cfg, env, path = trimmed
    with h5py.File(path, "r") as f:
        for key in ("schedgen_version", "created", "model", "config", "config_sha256"):
            assert key in f.attrs
        assert f.attrs["config"] == cfg.text and f.attrs["model"] == "f16"
        assert f["altitude"].attrs["units"] == "ft" and f["airspeed"].attrs["units"] == "ft/s"
        assert [s.decode() for s in f["state"][()]][:3] == ["vt", "alpha", "beta"]
        assert [s.decode() for s in f["input_units"][()]] == ["1", "deg", "deg", "deg"]
        assert f["trim/feasible"].dtype == np.int8
        assert f["trim/x"].shape == (3, 3, 13) and f["linear/A"].shape == (3, 3, 13, 13)
        assert f["linear/B"].shape == (3, 3, 13, 4)
        # every axis of every dataset has a dimension scale; every variable has units (or element_units)/long_name
        def visit(name, obj):
            if isinstance(obj, h5py.Dataset) and not obj.is_scale:
                # a unit, or (mixed-unit arrays, CF: no units) how each element's unit follows from the labels
                assert ("units" in obj.attrs or "element_units" in obj.attrs) and "long_name" in obj.attrs, name
                for dim in obj.dims:
                    assert len(dim) == 1, (name, dim)
        f.visititems(visit)


def test_xarray_opens_trim_with_named_dimensions(trimmed):
    _, env, path = trimmed
    ds = xr.open_dataset(path, engine="h5netcdf", group="trim")
    assert ds["x"].dims == ("altitude", "airspeed", "state")
    assert ds["feasible"].dims == ("altitude", "airspeed")
    assert list(ds["altitude"].values) == [0.0, 20000.0, 40000.0]
    assert ds["x"].attrs["long_name"]
    np.testing.assert_array_equal(ds["feasible"].values, env.feasible)
    lin = xr.open_dataset(path, engine="h5netcdf", group="linear")
    assert lin["A"].dims == ("altitude", "airspeed", "state", "state_wrt")
    a = lin["A"].sel(altitude=20000.0, airspeed=400.0, state="q", state_wrt="alpha").item()
    k = env.states
    assert a == env.A[1, 1, k.index("q"), k.index("alpha")]


def test_roundtrip(trimmed):
    _, env, path = trimmed
    back = read_envelope(path)
    np.testing.assert_array_equal(back.feasible, env.feasible)
    np.testing.assert_array_equal(back.A, env.A)
    assert list(back.reason.ravel()) == list(env.reason.ravel())
    assert back.axis_names == ["altitude", "airspeed"]


def test_atomic_write_leaves_nothing_on_failure(tmp_path):
    target = tmp_path / "out.h5"
    with pytest.raises(RuntimeError):
        with atomic_new_file(target) as f:
            f.create_dataset("x", data=[1.0])
            raise RuntimeError("interrupted")
    assert list(tmp_path.iterdir()) == []


def test_bad_files_are_reported(tmp_path):
    with pytest.raises(ScheduleFileError, match="does not exist"):
        read_envelope(tmp_path / "missing.h5")
    junk = tmp_path / "junk.h5"
    junk.write_bytes(b"not hdf5 at all")
    with pytest.raises(ScheduleFileError, match="not a readable HDF5"):
        read_envelope(junk)
    other = tmp_path / "other.h5"
    with h5py.File(other, "w") as f:
        f["x"] = 1
    with pytest.raises(ScheduleFileError, match="not a schedgen schedule"):
        read_envelope(other)
