"""The schedule as the netCDF/CF ecosystem reads it: ``ncdump -h`` (netCDF-C) opens it, xarray's
``decode_cf`` decodes every group without a warning and gives back exactly what h5py reads, and
the CF attributes are there (Conventions, flags, _FillValue, real units, standard names)."""

from __future__ import annotations

import shutil
import subprocess
import warnings

import h5py
import numpy as np
import pytest
import xarray as xr
from conftest import DESIGN_SECTIONS

from schedgen.run import pipeline
from schedgen.schedule.file import CONVENTIONS, FLAG_MEANINGS, is_unit

# 3 x 4 with infeasible nodes (NaN holes) and a parameter axis with a descriptive "unit"
CONFIG = """
[model]
name = "f16"
[grid]
altitude = [0.0, 20000.0, 40000.0]
airspeed = [150.0, 350.0, 550.0, 750.0]
xcg = [0.3, 0.35]
""" + DESIGN_SECTIONS


@pytest.fixture(scope="module")
def run_file(tmp_path_factory):
    path = tmp_path_factory.mktemp("cf") / "f16.h5"
    pipeline.run(pipeline.parse_config(CONFIG), path)
    return path


def _groups(path):
    names = []
    with h5py.File(path, "r") as f:
        f.visititems(lambda n, o: names.append(n) if isinstance(o, h5py.Group) and any(
            isinstance(v, h5py.Dataset) for v in o.values()) else None)
    return names


def test_cf_attributes(run_file):
    with h5py.File(run_file, "r") as f:
        assert f.attrs["Conventions"] == CONVENTIONS
        assert f["altitude"].attrs["standard_name"] == "altitude"
        assert f["airspeed"].attrs["standard_name"] == "platform_speed_wrt_air"
        # the F-16's xcg "unit" is a description: the axis is dimensionless and says what it is
        assert f["xcg"].attrs["units"] == "1" and "chord" in f["xcg"].attrs["units_description"]
        seen = {"flags": 0, "fill": 0, "element_units": 0}

        def visit(name, ds):
            if not isinstance(ds, h5py.Dataset):
                return
            units = ds.attrs.get("units")
            if units is not None:
                assert is_unit(str(units)), (name, units)
            elif not ds.is_scale:
                assert ds.attrs.get("element_units"), name
                seen["element_units"] += 1
            if ds.dtype.kind == "f" and not ds.is_scale:
                assert np.isnan(ds.attrs["_FillValue"]) and np.isnan(ds.fillvalue), name
                seen["fill"] += 1
            if ds.dtype == np.int8 and name.rsplit("/", 1)[-1] in FLAG_MEANINGS:
                assert list(ds.attrs["flag_values"]) == [0, 1] and ds.attrs["flag_values"].dtype == np.int8
                assert len(str(ds.attrs["flag_meanings"]).split()) == 2, name
                seen["flags"] += 1

        f.visititems(visit)
    # trim/feasible, design/<loop>/designed, margins/<loop>/stable and meets_requirements
    assert seen["flags"] == 1 + 2 + 2 * 2
    assert seen["fill"] > 40 and seen["element_units"] > 10


def test_is_unit():
    for good in ("ft", "ft/s", "lbf/ft^2", "kg/m^3", "rad/s", "1", "1/s", "dB", "deg", "slug ft^2", "percent"):
        assert is_unit(good), good
    for bad in ("mixed", "see /state_units", "mixed (see /state_units)", "fraction of mean aerodynamic chord",
                "model units / s", "/state_units[state]", ""):
        assert not is_unit(bad), bad


def test_xarray_decode_cf_every_group(run_file):
    """decode_cf on the raw variables: no warning, NaN holes stay NaN, flags and strings intact."""
    groups = _groups(run_file)
    assert {"trim", "linear", "design/pitch", "margins/lateral"} <= set(groups)
    with h5py.File(run_file, "r") as f:
        for g in [None, *groups]:
            raw = xr.open_dataset(run_file, engine="h5netcdf", group=g, decode_cf=False)
            with warnings.catch_warnings():
                warnings.simplefilter("error")
                ds = xr.decode_cf(raw)
            for name, var in ds.data_vars.items():
                stored = f[(g + "/" if g else "") + name][()]
                if stored.dtype.kind in "OS":
                    assert [v.decode() if isinstance(v, bytes) else v for v in np.ravel(stored)] == list(np.ravel(var.values))
                else:
                    np.testing.assert_array_equal(var.values, stored, err_msg=f"{g}/{name}")
                    assert var.dtype == stored.dtype, (g, name)
    trim = xr.open_dataset(run_file, engine="h5netcdf", group="trim")
    assert trim["feasible"].attrs["flag_meanings"] == "infeasible feasible"
    assert np.isnan(trim["x"].values[trim["feasible"].values == 0]).all()
    assert trim["x"].encoding["_FillValue"] != trim["x"].encoding["_FillValue"]  # NaN


def test_ncdump_reads_the_file(run_file):
    ncdump = shutil.which("ncdump")
    if ncdump is None:
        pytest.skip("ncdump not installed (Debian package netcdf-bin; .ci/run installs it)")
    r = subprocess.run([ncdump, "-h", str(run_file)], capture_output=True, text=True, timeout=60)
    assert r.returncode == 0, r.stderr
    out = r.stdout
    assert f':Conventions = "{CONVENTIONS}"' in out
    assert 'feasible:flag_meanings = "infeasible feasible"' in out
    assert "x:_FillValue = NaN" in out
    assert 'airspeed:standard_name = "platform_speed_wrt_air"' in out
    for group in ("group: trim", "group: linear", "group: design", "group: pitch", "group: margins"):
        assert group in out
    # a whole group's data, not only the header
    r = subprocess.run([ncdump, "-v", "feasible", "-g", "trim", str(run_file)], capture_output=True, text=True, timeout=60)
    assert r.returncode == 0 and "feasible =" in r.stdout, r.stderr
