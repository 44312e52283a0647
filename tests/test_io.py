"""The HDF5 dataset file: round trip, layout, atomic writing and the reader's validation."""

import json
import re
from datetime import UTC, datetime, timedelta

import h5py
import numpy as np
import pytest

from datagen import __version__
from datagen.geometry import BearingGeometry, bearing
from datagen.io import (
    DatasetError,
    atomic_directory,
    atomic_output,
    hidden_name,
    read_dataset,
    write_dataset,
)

N_SAMPLES, N_CHANNELS, LENGTH = 3, 2, 500


@pytest.fixture
def contents():
    rng = np.random.default_rng(7)
    return {
        "signals": rng.normal(size=(N_SAMPLES, N_CHANNELS, LENGTH)),
        "fs": 12_000.0,
        "labels": [0, 2, 1],
        "label_names": ["healthy", "outer", "inner"],
        "channels": ["x", "y"],
        "conditions": {
            "rpm": (np.array([1500.0, 1750.0, 2000.0]), "rpm"),
            "load_n": (np.array([40.0, 50.0, 60.0]), "N"),
        },
        "config_toml": '[operating]\nrpm = 1750.0\n\n[bearing]\nname = "ER-16K"\n',
        "bearing": bearing("ER-16K"),
        "seed": 1234,
        "extra_attrs": {"note": "test", "weights": [1.0, 2.0], "mixed": [1, "a"], "none": None},
    }


def test_round_trip(tmp_path, contents):
    path = write_dataset(tmp_path / "data.h5", **contents)
    data = read_dataset(path)
    assert data.signals.dtype == np.float32
    np.testing.assert_allclose(data.signals, contents["signals"], rtol=1e-6)
    assert data.labels.dtype == np.int32 and data.labels.tolist() == [0, 2, 1]
    assert data.label_names == ["healthy", "outer", "inner"]
    assert data.channels == ["x", "y"] and data.fs == 12_000.0
    assert data.conditions.keys() == {"rpm", "load_n"}
    values, units = data.conditions["rpm"]
    assert units == "rpm" and values.tolist() == [1500.0, 1750.0, 2000.0]
    assert data.conditions["load_n"][1] == "N"
    assert data.config == contents["config_toml"]
    assert data.bearing == bearing("ER-16K")
    assert data.seed == 1234
    assert data.attrs["schema_version"] == 1
    assert data.attrs["generator"] == f"bearingsim {__version__}"
    created = datetime.fromisoformat(data.attrs["created"])
    assert created.utcoffset() == timedelta(0)
    assert abs(datetime.now(UTC) - created) < timedelta(minutes=5)
    # Extra attributes: natively where HDF5 can, JSON text otherwise.
    assert data.attrs["note"] == "test" and data.attrs["weights"] == [1.0, 2.0]
    assert json.loads(data.attrs["mixed"]) == [1, "a"]
    assert json.loads(data.attrs["none"]) is None


def test_layout_for_outside_tools(tmp_path, contents):
    path = write_dataset(tmp_path / "data.h5", **contents)
    with h5py.File(path, "r") as file:
        signals = file["signals"]
        assert signals.shape == (N_SAMPLES, N_CHANNELS, LENGTH)
        assert signals.dtype == np.float32
        assert signals.chunks == (1, N_CHANNELS, LENGTH)
        assert signals.compression == "gzip" and signals.shuffle and signals.fletcher32
        assert file["labels"].fletcher32 and file["conditions/rpm"].fletcher32
        assert signals.attrs["units"] == "m/s^2" and signals.attrs["fs"] == 12_000.0
        assert list(signals.attrs["channels"]) == ["x", "y"]
        assert file["labels"].dtype == np.int32
        assert file["conditions/load_n"].attrs["units"] == "N"
        assert json.loads(file.attrs["bearing"]) == bearing("ER-16K").to_dict()
        assert list(file.attrs["label_names"]) == ["healthy", "outer", "inner"]


def test_seed_none_is_omitted(tmp_path, contents):
    path = write_dataset(tmp_path / "data.h5", **{**contents, "seed": None})
    assert read_dataset(path).seed is None
    with h5py.File(path, "r") as file:
        assert "seed" not in file.attrs


def test_user_defined_bearing_round_trips(tmp_path, contents):
    custom = BearingGeometry("rig-7", 11, 6e-3, 40e-3, radial_clearance=2e-6)
    path = write_dataset(tmp_path / "data.h5", **{**contents, "bearing": custom})
    assert read_dataset(path).bearing == custom


def test_failed_write_leaves_no_file(tmp_path, contents):
    # object() has neither an HDF5 nor a JSON form: the write fails after the datasets exist.
    broken = {**contents, "extra_attrs": {"bad": object()}}
    with pytest.raises(TypeError):
        write_dataset(tmp_path / "data.h5", **broken)
    assert list(tmp_path.iterdir()) == []


def test_failed_write_keeps_the_previous_file(tmp_path, contents):
    path = write_dataset(tmp_path / "data.h5", **contents)
    before = path.read_bytes()
    with pytest.raises(TypeError):
        write_dataset(path, **{**contents, "extra_attrs": {"bad": object()}})
    assert path.read_bytes() == before
    assert list(tmp_path.iterdir()) == [path]


def test_atomic_output_renames_only_on_success(tmp_path):
    target = tmp_path / "out.txt"
    with atomic_output(target) as temporary:
        assert temporary.parent == tmp_path and temporary != target
        temporary.write_text("done")
        assert not target.exists()
    assert target.read_text() == "done"
    with pytest.raises(RuntimeError), atomic_output(target) as temporary:
        temporary.write_text("half")
        raise RuntimeError("interrupted")
    assert target.read_text() == "done"
    assert list(tmp_path.iterdir()) == [target]


@pytest.mark.parametrize(
    "change, message",
    [
        ({"signals": np.zeros((2, 5))}, "[N, C, L]"),
        ({"channels": ["x"]}, "channel names"),
        ({"labels": [0, 1]}, "labels"),
        ({"labels": [0, 1, 3]}, "label_names"),
        ({"conditions": {"rpm": (np.zeros(2), "rpm")}}, "condition 'rpm'"),
        ({"conditions": {"rpm": (np.zeros(3), None)}}, "units"),
        ({"extra_attrs": {"seed": 1}}, "seed"),
        ({"fs": 0.0}, "fs"),
    ],
)
def test_writer_rejects_inconsistent_contents(tmp_path, contents, change, message):
    with pytest.raises(ValueError, match=re.escape(message)):
        write_dataset(tmp_path / "data.h5", **{**contents, **change})
    assert list(tmp_path.iterdir()) == []


def _delete_attr(node_name, attr):
    def damage(file):
        del file[node_name].attrs[attr]

    return damage


def _set_root_attr(attr, value):
    def damage(file):
        file.attrs[attr] = value

    return damage


def _delete_node(name):
    def damage(file):
        del file[name]

    return damage


@pytest.mark.parametrize(
    "damage, field",
    [
        (_delete_attr("/", "schema_version"), "schema_version"),
        (_set_root_attr("schema_version", 2), "schema_version 2"),
        (_delete_attr("/", "label_names"), "label_names"),
        (_delete_attr("/", "config"), "config"),
        (_delete_node("signals"), "signals"),
        (_delete_attr("signals", "units"), "units"),
        (_delete_attr("signals", "fs"), "fs"),
        (_delete_attr("conditions/rpm", "units"), "units"),
        (_delete_node("labels"), "labels"),
        (_delete_node("conditions"), "conditions"),
        (_set_root_attr("bearing", '{"name": "x"}'), "bearing"),
    ],
)
def test_reader_names_the_file_and_the_bad_field(tmp_path, contents, damage, field):
    path = write_dataset(tmp_path / "data.h5", **contents)
    with h5py.File(path, "r+") as file:
        damage(file)
    with pytest.raises(DatasetError) as error:
        read_dataset(path)
    assert str(path) in str(error.value) and field in str(error.value)


def test_reader_rejects_a_file_that_is_not_hdf5(tmp_path):
    path = tmp_path / "notes.h5"
    path.write_text("not HDF5")
    with pytest.raises(DatasetError, match="cannot open as HDF5"):
        read_dataset(path)
    with pytest.raises(DatasetError, match="missing.h5"):
        read_dataset(tmp_path / "missing.h5")


def test_a_run_directory_killed_between_its_two_renames_is_put_back_by_the_next_run(tmp_path):
    """kill -9 after the earlier run was moved aside, before the new one took its name: the
    next run into the same folder puts the earlier one back, and removes the dead partial."""
    out = tmp_path / "run"
    replaced, partial = hidden_name(out, ".replaced"), hidden_name(out, ".partial")
    replaced.mkdir()
    (replaced / "model.pt").write_text("the earlier run")
    partial.mkdir()
    (partial / "model.pt").write_text("the killed run's")
    with pytest.raises(KeyboardInterrupt), atomic_directory(out) as folder:
        assert (out / "model.pt").read_text() == "the earlier run" and not any(folder.iterdir())
        (folder / "model.pt").write_text("an interrupted run's")
        raise KeyboardInterrupt
    assert [path.name for path in tmp_path.iterdir()] == ["run"]
    assert (out / "model.pt").read_text() == "the earlier run"
