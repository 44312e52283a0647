"""Importers of real data (diagnosis.importers, `diagnosis import`): CWRU and MFPT file names,
units, rates, the 48 kHz normal file's decimation, recording ids, the bundled CWRU excerpt and
the one-line errors for bad files (exit status 2, the file named, nothing written)."""

import contextlib
import csv
import io
import json
import os
import sys
from pathlib import Path

import h5py
import numpy as np
import pytest
import scipy.io

from datagen.geometry import bearing
from datagen.io import SIGNAL_UNITS, read_dataset
from diagnosis.cli import main
from diagnosis.data import split
from diagnosis.importers import (
    CWRU_NOMINAL_RPM,
    STANDARD_GRAVITY,
    Recording,
    read_cwru_file,
    read_mfpt_file,
    write_recordings,
)

EXCERPT = Path(__file__).resolve().parent.parent / "data" / "cwru_excerpt.h5"
REALDATA = Path(os.environ.get("BEARINGSIM_REALDATA", "/nonexistent"))
"""A directory holding cwru/ and MANIFEST.csv of the real data (optional; the test that reads
it is skipped without it)."""


def run(argv) -> tuple[int, str, str]:
    """main(argv) in-process: (exit status, stdout, stderr)."""
    stdout, stderr = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(stdout), contextlib.redirect_stderr(stderr):
        status = main([str(arg) for arg in argv])
    return status, stdout.getvalue(), stderr.getvalue()


def cwru_file(directory: Path, name: str, signal_g, rpm: int | None = 1790) -> Path:
    """A CWRU-style .mat file: X<nnn>_DE_time (column, g), X<nnn>_FE_time and X<nnn>RPM."""
    number = int(name.removesuffix(".mat").rsplit("_", 1)[1])
    signal = np.asarray(signal_g, dtype=np.float64)[:, None]
    variables = {f"X{number:03d}_DE_time": signal, f"X{number:03d}_FE_time": 0.5 * signal}
    if rpm is not None:
        variables[f"X{number:03d}RPM"] = np.array([[rpm]], dtype=np.uint16)
    path = directory / name
    scipy.io.savemat(path, variables)
    return path


def mfpt_file(directory: Path, name: str, signal_g, load: float = 50.0) -> Path:
    path = directory / name
    path.parent.mkdir(parents=True, exist_ok=True)
    bearing = {"gs": np.asarray(signal_g, dtype=np.float64)[:, None], "sr": 48828.0}
    scipy.io.savemat(path, {"bearing": {**bearing, "rate": 25.0, "load": load}})
    return path


def tone_amplitude(signal: np.ndarray, fs: float, frequency: float) -> float:
    t = np.arange(signal.size) / fs
    return 2 * abs(np.mean(signal * np.exp(-2j * np.pi * frequency * t)))


@pytest.mark.parametrize(
    ("name", "label", "size", "clock", "load"),
    [
        ("12k_Drive_End_B007_1_119.mat", "ball", 0.007, None, 1),
        ("12k_Drive_End_IR014_2_170.mat", "inner", 0.014, None, 2),
        ("12k_Drive_End_OR021@3_0_246.mat", "outer", 0.021, 3, 0),
        ("normal_3_100.mat", "healthy", 0.0, None, 3),
    ],
)
def test_cwru_name_gives_label_size_clock_load_and_id(tmp_path, name, label, size, clock, load):
    recording = read_cwru_file(cwru_file(tmp_path, name, np.ones(48000)))
    assert (recording.label, recording.fs, recording.rpm) == (label, 12000.0, 1790.0)
    assert recording.recording == int(name.removesuffix(".mat").rsplit("_", 1)[1])
    assert recording.conditions["fault_size_in"] == (size, "in")
    assert recording.conditions["load_hp"] == (load, "hp")
    np.testing.assert_equal(
        recording.conditions["clock"], (np.nan if clock is None else clock, "h")
    )
    assert recording.source == name


def test_cwru_signal_in_m_per_s2_and_nominal_rpm_without_measured_speed(tmp_path):
    path = cwru_file(tmp_path, "12k_Drive_End_IR007_2_107.mat", np.full(1000, 0.5), rpm=None)
    recording = read_cwru_file(path)
    np.testing.assert_allclose(recording.signal, 0.5 * STANDARD_GRAVITY)
    assert recording.rpm == CWRU_NOMINAL_RPM[2]


def test_cwru_normal_file_is_decimated_from_48_khz(tmp_path):
    fs = 48000.0
    t = np.arange(int(2 * fs)) / fs
    signal = np.sin(2 * np.pi * 1000 * t) + np.sin(2 * np.pi * 10000 * t)
    recording = read_cwru_file(cwru_file(tmp_path, "normal_0_97.mat", signal))
    assert recording.fs == 12000.0 and recording.signal.size == t.size // 4
    assert recording.conditions["fs_original"] == (fs, "Hz")
    middle = recording.signal[1000:-1000]
    # 1 kHz passes; 10 kHz would alias to 2 kHz at 12 kHz, and the anti-aliasing FIR removes it
    assert tone_amplitude(middle, 12000, 1000) == pytest.approx(STANDARD_GRAVITY, rel=0.01)
    assert tone_amplitude(middle, 12000, 2000) < 1e-2 * STANDARD_GRAVITY


def test_write_recordings_cuts_samples_and_keeps_recording_ids(tmp_path):
    recordings = [
        Recording(np.arange(250.0), 100.0, "inner", 1500.0, 7, {"load_hp": (1.0, "hp")}, "a"),
        Recording(np.arange(100.0), 100.0, "healthy", 1600.0, 3, {}, "b"),
    ]
    path = write_recordings(tmp_path / "d.h5", recordings, bearing=bearing("6205"), source="test")
    data = read_dataset(path)
    assert data.shape == (3, 1, 100) and data.fs == 100.0
    assert [data.label_names[i] for i in data.labels] == ["inner", "inner", "healthy"]
    assert data.conditions["recording"][0].tolist() == [7, 7, 3]
    assert data.conditions["offset_s"][0].tolist() == [0.0, 1.0, 0.0]
    assert data.conditions["rpm"][0].tolist() == [1500.0, 1500.0, 1600.0]
    load = data.conditions["load_hp"][0]
    assert load[:2].tolist() == [1.0, 1.0] and np.isnan(load[2])
    np.testing.assert_array_equal(data.signals[1, 0], np.arange(100.0, 200.0))


def _recording(fs=100.0, label="inner", recording=1, points=200):
    return Recording(np.zeros(points), fs, label, 1500.0, recording, source=f"r{recording}.mat")


@pytest.mark.parametrize(
    ("recordings", "message"),
    [
        ([_recording(), _recording(fs=50.0, recording=2)], "different rates"),
        ([_recording(), _recording(label="ball")], "unique"),
        ([_recording(label="compound")], "r1.mat: label 'compound'"),
        ([_recording(points=50)], "r1.mat: need a 1-D signal of at least 100 points"),
    ],
)
def test_write_recordings_rejects_bad_input(tmp_path, recordings, message):
    with pytest.raises(ValueError, match=message):
        write_recordings(tmp_path / "d.h5", recordings, bearing=bearing("6205"), source="test")
    assert not list(tmp_path.iterdir())


def test_import_cwru_cli_writes_all_files_of_a_directory(tmp_path):
    source = tmp_path / "cwru"
    source.mkdir()
    cwru_file(source, "12k_Drive_End_B007_0_118.mat", np.ones(25000))
    cwru_file(source, "12k_Drive_End_OR007@6_1_131.mat", np.ones(12000), rpm=1773)
    cwru_file(source, "normal_0_97.mat", np.ones(4 * 12000))
    out = tmp_path / "cwru.h5"
    status, _, stderr = run(["import", "cwru", source, "--out", out, "--length", 6000])
    assert status == 0, stderr
    assert (
        "8 samples of 6000 points at 12000 Hz from 3 recordings (2 healthy, 2 outer, 4 ball)"
        in stderr
    )
    data = read_dataset(out)
    assert data.shape == (8, 1, 6000) and data.fs == 12000.0
    assert data.attrs["source"].startswith("CWRU") and data.bearing.name == "6205-2RS"
    assert [data.label_names[i] for i in data.labels] == ["ball"] * 4 + ["outer"] * 2 + [
        "healthy"
    ] * 2
    assert data.conditions["recording"][0].tolist() == [118] * 4 + [131] * 2 + [97] * 2
    assert data.conditions["rpm"][0].tolist() == [1790.0] * 4 + [1773.0] * 2 + [1790.0] * 2
    np.testing.assert_allclose(data.signals[:6], STANDARD_GRAVITY, rtol=1e-6)


def test_import_mfpt_cli_labels_rates_speeds_and_ids(tmp_path):
    source = tmp_path / "mfpt"
    mfpt_file(source / "train_data", "InnerRaceFault_vload_1.mat", np.ones(2 * 48828), load=0)
    mfpt_file(source / "test_data", "OuterRaceFault_vload_6.mat", np.ones(48828), load=250)
    out = tmp_path / "mfpt.h5"
    status, _, stderr = run(["import", "mfpt", source, "--out", out])
    assert status == 0, stderr
    data = read_dataset(out)
    assert data.shape == (3, 1, 48828) and data.fs == 48828.0
    assert data.bearing.n_balls == 8 and data.bearing.ball_diameter == pytest.approx(0.235 * 0.0254)
    # ids in sorted path order: test_data/ before train_data/
    assert [data.label_names[i] for i in data.labels] == ["outer", "inner", "inner"]
    assert data.conditions["recording"][0].tolist() == [1, 2, 2]
    assert data.conditions["load_lbs"][0].tolist() == [250.0, 0.0, 0.0]
    assert set(data.conditions["rpm"][0]) == {1500.0}
    np.testing.assert_allclose(data.signals, STANDARD_GRAVITY, rtol=1e-6)


def test_read_mfpt_file_needs_the_bearing_struct(tmp_path):
    path = tmp_path / "InnerRaceFault_vload_2.mat"
    scipy.io.savemat(path, {"bearing": {"gs": np.ones((100, 1)), "sr": 48828.0}})
    with pytest.raises(ValueError, match=r"InnerRaceFault_vload_2.mat: .*fields rate, load"):
        read_mfpt_file(path, 1)


def _lfs_pointer(path: Path) -> None:
    path.write_text(
        "version https://git-lfs.github.com/spec/v1\n"
        "oid sha256:16bf48babcf1c7ac224bc1a81cd9eafdb27e42d5cf559761907e067e8eeadf3c\n"
        "size 3903344\n"
    )


def _truncated(path: Path) -> None:
    cwru_file(path.parent, path.name, np.ones(20000))
    path.write_bytes(path.read_bytes()[:5000])


def _no_drive_end(path: Path) -> None:
    scipy.io.savemat(path, {"X105_FE_time": np.ones((1000, 1)), "X105RPM": 1797})


@pytest.mark.parametrize(
    ("name", "make", "message"),
    [
        ("12k_Drive_End_IR007_0_105.mat", _lfs_pointer, "Git LFS pointer"),
        ("12k_Drive_End_IR007_0_105.mat", _truncated, "not a readable MATLAB file"),
        ("12k_Drive_End_IR007_0_105.mat", lambda p: p.write_text("hello"), "not a readable"),
        ("12k_Drive_End_IR007_0_105.mat", _no_drive_end, "no drive-end signal"),
        ("12k_Drive_End_XR007_0_105.mat", _no_drive_end, "unknown CWRU file name"),
    ],
)
def test_import_cwru_bad_file_is_a_one_line_error_naming_it(tmp_path, name, make, message):
    source = tmp_path / "cwru"
    source.mkdir()
    cwru_file(source, "12k_Drive_End_B007_0_118.mat", np.ones(12000))
    make(source / name)
    out = tmp_path / "out.h5"
    status, stdout, stderr = run(["import", "cwru", source, "--out", out])
    assert status == 2 and stdout == ""
    assert stderr.startswith("diagnosis: error: ") and stderr.count("\n") == 1
    assert name in stderr and message in stderr
    assert sorted(p.name for p in tmp_path.iterdir()) == ["cwru"]


def test_import_errors_for_the_directory_and_the_options(tmp_path):
    status, _, stderr = run(["import", "mfpt", tmp_path / "none", "--out", tmp_path / "x.h5"])
    assert status == 2 and "none: not a directory" in stderr
    status, _, stderr = run(["import", "mfpt", tmp_path, "--out", tmp_path / "x.h5"])
    assert status == 2 and "no .mat files" in stderr
    status, _, stderr = run(["import", "cwru", tmp_path, "--out", tmp_path / "x.h5", "--length", 0])
    assert status == 2 and "--length must be >= 1" in stderr
    status, _, stderr = run(["import", "cwru", tmp_path, "--out", tmp_path / "no" / "x.h5"])
    assert status == 2 and "does not exist" in stderr
    mfpt_file(tmp_path, "BaselineFault_1.mat", np.ones(48828))
    status, _, stderr = run(["import", "mfpt", tmp_path, "--out", tmp_path / "x.h5"])
    assert status == 2 and "BaselineFault_1.mat: unknown MFPT file name" in stderr


def test_bundled_cwru_excerpt():
    with h5py.File(EXCERPT, "r") as file:
        assert file["signals"].attrs["units"] == SIGNAL_UNITS
    data = read_dataset(EXCERPT)
    assert data.fs == 12000.0 and data.shape == (16, 1, 12000) and data.channels == ["y"]
    assert data.label_names == ["healthy", "inner", "outer", "ball"]
    assert np.bincount(data.labels).tolist() == [4, 4, 4, 4]
    assert data.bearing.name == "6205-2RS" and "Case Western" in data.attrs["citation"]
    assert "sha256" in data.attrs["source_files"]
    assert set(data.conditions["load_hp"][0]) == {0.0, 2.0}
    rpm = data.conditions["rpm"][0]
    assert rpm.min() >= CWRU_NOMINAL_RPM[2] - 5 and rpm.max() <= CWRU_NOMINAL_RPM[0] + 5
    recordings = data.conditions["recording"][0]
    assert len(set(recordings)) == 7
    for recording in set(recordings):  # one label per recording
        assert len(set(data.labels[recordings == recording])) == 1
    rms = np.sqrt(np.mean(data.signals.astype(np.float64) ** 2, axis=(1, 2)))
    assert np.all((rms > 0.3) & (rms < 100))  # m/s^2: 0.03 .. 10 g


@pytest.mark.skipif(not (REALDATA / "cwru").is_dir(), reason="set BEARINGSIM_REALDATA")
def test_import_the_whole_cwru_directory_matches_the_manifest(tmp_path):
    out = tmp_path / "cwru.h5"
    status, _, stderr = run(["import", "cwru", REALDATA / "cwru", "--out", out])
    assert status == 0, stderr
    data = read_dataset(out, load_signals=False)
    with open(REALDATA / "MANIFEST.csv", newline="") as stream:
        rows = [row for row in csv.DictReader(stream) if row["dataset"] == "cwru"]
    recordings = data.conditions["recording"][0]
    assert len(set(recordings)) == len(rows)
    for row in rows:
        number = int(row["file"].removesuffix(".mat").rsplit("_", 1)[1])
        chosen = recordings == number
        points = int(row["n_samples"]) * 12000 // int(row["fs_hz"])
        assert chosen.sum() == points // 12000, row["file"]
        assert {data.label_names[i] for i in data.labels[chosen]} == {row["label"]}
        assert set(data.conditions["rpm"][0][chosen]) == {float(row["rpm_in_file"])}
        assert set(data.conditions["load_hp"][0][chosen]) == {float(row["load_hp"])}


def test_excerpt_split_by_recording_keeps_recordings_whole():
    train, test = split(EXCERPT, method="by-condition", condition="recording", test_fraction=0.3)
    recordings = read_dataset(EXCERPT, load_signals=False).conditions["recording"][0]
    assert test.size and not set(recordings[train]) & set(recordings[test])


# --- the formats data acquisition systems write (issue 28, item 5) ----------------------------

DAQ_FS = 1000.0


def daq_tone(frequency: float) -> np.ndarray:
    return 0.5 * np.sin(2 * np.pi * frequency * np.arange(2000) / DAQ_FS)


def import_daq(directory: Path, *rows: str) -> tuple[int, str, Path]:
    """`diagnosis import manifest` of `rows` (path,label,fs,rpm,channel,units,bearing)."""
    manifest = directory / "manifest.csv"
    manifest.write_text("\n".join(["path,label,fs,rpm,channel,units,bearing", *rows]) + "\n")
    out = directory / "out.h5"
    status, _, stderr = run(["import", "manifest", manifest, "--out", out])
    assert not (status and out.exists())
    return status, stderr, out


def write_tdms(path: Path, channels: dict[str, tuple[np.ndarray, str]], fs=DAQ_FS) -> None:
    """A LabVIEW TDMS file of group 'Rig', one channel per entry: name -> (values, unit)."""
    nptdms = pytest.importorskip("nptdms")
    objects = [
        nptdms.ChannelObject(
            "Rig", name, values, properties={"wf_increment": 1 / fs, "unit_string": unit}
        )
        for name, (values, unit) in channels.items()
    ]
    with nptdms.TdmsWriter(path) as writer:
        writer.write_segment(objects)


def write_uff(path: Path, records: dict[str, tuple[np.ndarray, str]], fs=DAQ_FS) -> None:
    """A Universal File Format file of type-58 time responses: id1 -> (values, unit)."""
    pyuff = pytest.importorskip("pyuff")
    sets = [
        pyuff.prepare_58(
            binary=0,
            func_type=1,
            id1=name,
            rsp_node=node,
            rsp_dir=3,
            ref_node=node,
            ref_dir=3,
            ord_data_type=4,
            num_pts=values.size,
            abscissa_spacing=1,
            abscissa_min=0.0,
            abscissa_inc=1 / fs,
            abscissa_spec_data_type=17,
            ordinate_spec_data_type=12,
            ordinate_axis_units_lab=unit,
            orddenom_spec_data_type=0,
            data=values,
            x=np.arange(values.size) / fs,
        )
        for node, (name, (values, unit)) in enumerate(records.items(), start=1)
    ]
    pyuff.UFF(str(path)).write_sets(sets, mode="overwrite")


def test_a_tdms_channel_imports_by_name_with_its_rate_and_units(tmp_path):
    accel, tacho = daq_tone(10), daq_tone(3)
    write_tdms(tmp_path / "run.tdms", {"Accel": (accel, "g"), "Tacho": (tacho, "V")})
    write_tdms(tmp_path / "si.tdms", {"Accel": (daq_tone(20), "m/s\u00b2")})
    status, stderr, out = import_daq(
        tmp_path, "run.tdms,healthy,,1500,Accel,,6205", "si.tdms,inner,1000,1500,,,"
    )
    assert status == 0, stderr
    data = read_dataset(out)
    assert data.fs == DAQ_FS and data.shape == (4, 1, 1000)
    signals = data.signals[:, 0].astype(np.float64)
    np.testing.assert_allclose(signals[:2].reshape(-1), accel * STANDARD_GRAVITY, rtol=1e-6)
    np.testing.assert_allclose(signals[2:].reshape(-1), daq_tone(20), rtol=1e-6, atol=1e-7)
    channels = [entry["channel"] for entry in json.loads(data.attrs["recordings"])]
    assert channels == ["Rig/Accel", "Rig/Accel"]
    # by index, or group and name, the same channel
    for channel in ("0", "Rig/Accel"):
        (tmp_path / "out.h5").unlink()
        status, stderr, _ = import_daq(tmp_path, f"run.tdms,healthy,1000,1500,{channel},,6205")
        assert status == 0, stderr


def test_a_uff_time_record_imports_by_name_with_its_rate_and_units(tmp_path):
    z, x = daq_tone(10), daq_tone(30)
    write_uff(tmp_path / "test.uff", {"Point1 +Z": (z, "g"), "Point1 +X": (x, "m/s^2")})
    status, stderr, out = import_daq(
        tmp_path, "test.uff,,,1500,Point1 +X,,6205", "test.uff,outer,,1500,0,g,"
    )
    assert status == 0, stderr
    data = read_dataset(out)
    assert data.fs == DAQ_FS and data.label_names[-1] == "unknown"
    signals = data.signals[:, 0].astype(np.float64)
    np.testing.assert_allclose(signals[:2].reshape(-1), x, rtol=1e-6, atol=1e-7)
    np.testing.assert_allclose(signals[2:].reshape(-1), z * STANDARD_GRAVITY, rtol=1e-6)
    channels = [entry["channel"] for entry in json.loads(data.attrs["recordings"])]
    assert channels == ["Point1 +X", "Point1 +Z"]


@pytest.mark.parametrize(
    ("row", "message"),
    [
        ("run.tdms,healthy,,1500,,,6205", "2 channels ('Rig/Accel', 'Rig/Tacho'); say which"),
        ("run.tdms,healthy,,1500,Speed,,6205", "no channel 'Speed'; the file has 'Rig/Accel'"),
        ("run.tdms,healthy,,1500,Tacho,,6205", "channel 'Rig/Tacho' is in 'V'; allowed: an"),
        ("run.tdms,healthy,,1500,Accel,m/s^2,6205", "is in 'g', the row's units say 'm/s^2'"),
        ("run.tdms,healthy,2000,1500,Accel,,6205", "rate is 1000 Hz, the row says 2000"),
        ("test.uff,healthy,,1500,,,6205", "2 channels ('Point1 +Z', 'Point1 +X')"),
        ("test.uff,healthy,,1500,Point1 +Z,,6205", "'Point1 +Z' is in 'mV'; allowed: an"),
        ("broken.tdms,healthy,,1500,Accel,,6205", "not a readable TDMS file (truncated?)"),
        ("run.npy,healthy,,1500,,,6205", "no 'fs' given"),
        ("empty.tdms,healthy,,1500,,,6205", "empty.tdms: no channel with data"),
    ],
)
def test_daq_files_that_cannot_be_right_are_refused_naming_the_channel(tmp_path, row, message):
    write_tdms(tmp_path / "run.tdms", {"Accel": (daq_tone(10), "g"), "Tacho": (daq_tone(3), "V")})
    write_uff(
        tmp_path / "test.uff", {"Point1 +Z": (daq_tone(1), "mV"), "Point1 +X": (daq_tone(2), "g")}
    )
    (tmp_path / "broken.tdms").write_bytes((tmp_path / "run.tdms").read_bytes()[:-1000])
    write_tdms(tmp_path / "empty.tdms", {})
    np.save(tmp_path / "run.npy", daq_tone(10))
    status, stderr, _ = import_daq(tmp_path, row)
    assert status == 2 and stderr.count("\n") == 1 and "manifest.csv row 1 (" in stderr
    assert message in stderr, stderr


def test_a_missing_daq_library_names_the_extra(tmp_path, monkeypatch):
    write_tdms(tmp_path / "run.tdms", {"Accel": (daq_tone(10), "g")})
    monkeypatch.setitem(sys.modules, "nptdms", None)  # as if not installed
    status, stderr, _ = import_daq(tmp_path, "run.tdms,healthy,,1500,,,6205")
    assert status == 2 and "run.tdms: reading .tdms files needs the nptdms library" in stderr
    assert 'of the daq extra: pip install "bearingsim[daq]"' in stderr
