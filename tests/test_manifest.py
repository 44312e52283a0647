"""`diagnosis import manifest`: the user's own recordings (.mat v5/v7.3, .npy, .csv, .wav)
listed in a CSV file; label aliases, units, and one-line errors naming the row and the file
(exit status 2, nothing written)."""

import contextlib
import io
import json
import os
import subprocess
import sys
from pathlib import Path

import h5py
import numpy as np
import pytest
import scipy.io
import scipy.io.wavfile

from datagen.geometry import bearing
from datagen.io import read_dataset
from diagnosis.cli import main
from diagnosis.importers import LABEL_NAMES, STANDARD_GRAVITY, manifest_label

FS = 1000.0
N = 2000  # two 1 s samples per recording


def run(argv) -> tuple[int, str, str]:
    stdout, stderr = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(stdout), contextlib.redirect_stderr(stderr):
        status = main([str(arg) for arg in argv])
    return status, stdout.getvalue(), stderr.getvalue()


def tone(frequency: float, amplitude: float = 0.5) -> np.ndarray:
    return amplitude * np.sin(2 * np.pi * frequency * np.arange(N) / FS)


def write_manifest(directory: Path, header: str, *rows: str) -> Path:
    path = directory / "manifest.csv"
    path.write_text("\n".join([header, *rows]) + "\n")
    return path


def make_all_formats(directory: Path) -> dict[str, np.ndarray]:
    """One file per format in directory/files/, each a known signal; returns path -> the
    signal it should import as (m/s^2)."""
    files = directory / "files"
    files.mkdir()
    a, b, c, d, e = (tone(f) for f in (10, 20, 30, 40, 50))
    scipy.io.savemat(files / "v5.mat", {"acc": a[:, None], "other": np.ones((3, 3))})
    with h5py.File(files / "v73.mat", "w") as file:  # MATLAB v7.3: [N, 2] stored as (2, N)
        file["data"] = np.stack([b, 2 * b])
    np.save(files / "two.npy", np.stack([c, -c], axis=1))
    (files / "table.csv").write_text(
        "time,accel\n" + "".join(f"{i / FS},{v:.17g}\n" for i, v in enumerate(d))
    )
    scipy.io.wavfile.write(files / "pcm.wav", int(FS), np.round(e * 32767).astype(np.int16))
    return {
        "files/v5.mat": a,
        "files/v73.mat": 2 * b,
        "files/two.npy": -c * STANDARD_GRAVITY,
        "files/table.csv": d,
        "files/pcm.wav": np.round(e * 32767) / 32768,
    }


HEADER = "path,label,fs,rpm,variable,column,channel,recording,units,bearing"
ROWS = (
    "files/v5.mat,Normal,1000,1500,acc,,,,,6205",
    "files/v73.mat,inner race,1000,1600,data,,1,,,",
    "files/two.npy,OR,1000,1700,,,1,7,g,",
    "files/table.csv,Rolling_Element,1000,1800,,accel,,,,",
    "files/pcm.wav,ball,1000,1900,,,,,m/s^2,",
)


def test_round_trip_of_every_format_through_the_cli(tmp_path):
    expected = make_all_formats(tmp_path)
    manifest = write_manifest(tmp_path, HEADER, *ROWS)
    out = tmp_path / "mine.h5"
    status, stdout, stderr = run(["import", "manifest", manifest, "--out", out])
    assert status == 0, stderr
    assert stdout == "" and "10 samples of 1000 points at 1000 Hz from 5 recordings" in stderr
    data = read_dataset(out)
    assert data.fs == FS and data.shape == (10, 1, 1000) and data.channels == ["y"]
    assert data.label_names == ["healthy", "inner", "outer", "ball"]
    assert data.bearing == bearing("6205")
    recordings = data.conditions["recording"][0]
    assert recordings.tolist() == [1, 1, 2, 2, 7, 7, 4, 4, 5, 5]
    assert not any("name" in entry for entry in json.loads(data.attrs["recordings"]))
    assert data.labels.tolist() == [0, 0, 1, 1, 2, 2, 3, 3, 3, 3]
    assert (
        data.conditions["rpm"][0].tolist()
        == [1500] * 2 + [1600] * 2 + [1700] * 2 + [1800] * 2 + [1900] * 2
    )
    for index, signal in enumerate(expected.values()):
        got = data.signals[2 * index : 2 * index + 2, 0].astype(np.float64).reshape(-1)
        np.testing.assert_allclose(got, signal, rtol=1e-5, atol=1e-6)


def test_bearing_option_and_default_recording_ids(tmp_path):
    np.save(tmp_path / "x.npy", tone(5))
    manifest = write_manifest(tmp_path, "path,label,fs,rpm", "x.npy,healthy,1000,600")
    out = tmp_path / "out.h5"
    status, _, stderr = run(["import", "manifest", manifest, "--out", out, "--length", 500])
    assert status == 2 and "no bearing given" in stderr and "--bearing" in stderr
    assert not out.exists()
    status, _, stderr = run(
        ["import", "manifest", manifest, "--out", out, "--length", 500, "--bearing", "6205"]
    )
    assert status == 0, stderr
    data = read_dataset(out, load_signals=False)
    assert data.shape == (4, 1, 500) and set(data.conditions["recording"][0]) == {1}
    other = tmp_path / "other.h5"  # --out exists now: refused before --bearing is looked at
    status, _, stderr = run(["import", "manifest", manifest, "--out", other, "--bearing", "nope"])
    assert status == 2 and "--bearing: unknown bearing 'nope'" in stderr


@pytest.mark.parametrize(
    ("text", "name"),
    [
        ("healthy", "healthy"),
        ("NORMAL", "healthy"),
        ("Inner Race", "inner"),
        ("inner_race", "inner"),
        ("IR", "inner"),
        ("outer-race", "outer"),
        ("or", "outer"),
        ("B", "ball"),
        ("rolling  element", "ball"),
        ("Ball", "ball"),
    ],
)
def test_label_aliases(text, name):
    assert manifest_label(text) == name


def _lfs(path: Path) -> None:
    path.write_text("version https://git-lfs.github.com/spec/v1\noid sha256:00\nsize 9\n")


def _truncated_mat(path: Path) -> None:
    scipy.io.savemat(path, {"acc": np.ones((N, 1))})
    path.write_bytes(path.read_bytes()[:300])


def _truncated_npy(path: Path) -> None:
    np.save(path, np.ones(N))
    path.write_bytes(path.read_bytes()[:200])


def _truncated_wav(path: Path) -> None:
    scipy.io.wavfile.write(path, int(FS), np.ones(N, dtype=np.int16))
    path.write_bytes(path.read_bytes()[:20])


def _good_mat(path: Path) -> None:
    scipy.io.savemat(path, {"acc": np.ones((N, 1))})


def _two_column_csv(path: Path) -> None:
    path.write_text("a,b\n" + "1,2\n" * N)


def _counts(path: Path) -> None:
    np.save(path, np.round(1000 * tone(5)).astype(np.int16))


# (file name, how to make it, its manifest row after the path, expected message)
BAD_ROWS = [
    ("x.mat", None, "healthy,1000,600,acc,,6205", "no such file"),
    ("x.mat", _lfs, "healthy,1000,600,acc,,6205", "Git LFS pointer"),
    ("x.mat", _truncated_mat, "healthy,1000,600,acc,,6205", "not a readable MATLAB file"),
    ("x.mat", _good_mat, "healthy,1000,600,vib,,6205", "no variable 'vib'"),
    ("x.npy", _truncated_npy, "healthy,1000,600,,,6205", "not a readable .npy file"),
    ("x.npy", _counts, "healthy,1000,600,,,6205", "holds integers (int16), a recorder's counts"),
    ("x.wav", _truncated_wav, "healthy,1000,600,,,6205", "not a readable WAV file"),
    ("x.wav", lambda p: _good_wav(p, 8000), "healthy,1000,600,,,6205", "rate is 8000 Hz"),
    ("x.csv", _two_column_csv, "healthy,1000,600,,,6205", "say which in the 'column'"),
    ("x.csv", _two_column_csv, "healthy,1000,600,,c,6205", "no column 'c'"),
    ("x.mat", _good_mat, "cage,1000,600,acc,,6205", "unknown label 'cage'; allowed: healthy"),
    ("x.mat", _good_mat, "healthy,fast,600,acc,,6205", "'fs' must be a number"),
    ("x.mat", _good_mat, "healthy,1000,,acc,,6205", "no 'rpm' given"),
    ("x.mat", _good_mat, "healthy,1000,600,acc,,9999", "unknown bearing '9999'; known:"),
    ("x.txt", _two_column_csv, "healthy,1000,600,,,6205", "unknown format"),
    ("x.npy", Path.mkdir, "healthy,1000,600,,,6205", "a folder, not a recording"),
    ("rig", Path.mkdir, "healthy,1000,600,,,6205", "a folder, not a recording"),
]


def _good_wav(path: Path, rate: int) -> None:
    scipy.io.wavfile.write(path, rate, np.ones(N, dtype=np.int16))


@pytest.mark.parametrize(("name", "make", "row", "message"), BAD_ROWS)
def test_bad_row_is_a_one_line_error_naming_row_and_file(tmp_path, name, make, row, message):
    np.save(tmp_path / "good.npy", tone(5))
    if make is not None:
        make(tmp_path / name)
    manifest = write_manifest(
        tmp_path,
        "path,label,fs,rpm,variable,column,bearing",
        "good.npy,healthy,1000,600,,,6205",
        f"{name},{row}",
    )
    out = tmp_path / "out.h5"
    before = sorted(tmp_path.iterdir())
    status, stdout, stderr = run(["import", "manifest", manifest, "--out", out])
    assert status == 2 and stdout == ""
    assert stderr.startswith("diagnosis: error: ") and stderr.count("\n") == 1
    assert message in stderr, stderr
    assert "manifest.csv row 2 (" in stderr and name in stderr
    assert sorted(tmp_path.iterdir()) == before


@pytest.mark.parametrize(
    ("header", "rows", "message"),
    [
        ("path,label,fs", ("good.npy,healthy,1000",), "missing column(s) rpm"),
        ("path,label,fs,rpm,bearing", (), "no rows"),
        (
            "path,label,fs,rpm,bearing",
            ("good.npy,healthy,1000,600,6205", "good.npy,inner,2000,600,"),
            "row 2 (good.npy): fs 2000 Hz differs from row 1's 1000 Hz",
        ),
        (
            "path,label,fs,rpm,bearing",
            ("good.npy,healthy,1000,600,6205", "good.npy,inner,1000,600,6204"),
            "row 2 (good.npy): bearing '6204' differs from row 1's '6205'",
        ),
        (
            "path,label,fs,rpm,units,bearing",
            ("good.npy,healthy,1000,600,mV,6205",),
            "unknown units 'mv'",
        ),
    ],
)
def test_manifest_level_errors(tmp_path, header, rows, message):
    np.save(tmp_path / "good.npy", tone(5))
    manifest = write_manifest(tmp_path, header, *rows)
    out = tmp_path / "out.h5"
    status, _, stderr = run(["import", "manifest", manifest, "--out", out])
    assert status == 2 and stderr.count("\n") == 1 and "manifest.csv" in stderr
    assert message in stderr, stderr
    assert not out.exists()


def test_missing_manifest_and_short_signal(tmp_path):
    status, _, stderr = run(
        ["import", "manifest", tmp_path / "none.csv", "--out", tmp_path / "o.h5"]
    )
    assert status == 2 and "none.csv: cannot read" in stderr
    np.save(tmp_path / "good.npy", tone(5))
    manifest = write_manifest(tmp_path, "path,label,fs,rpm,bearing", "good.npy,ball,1000,6,6205")
    status, _, stderr = run(
        ["import", "manifest", manifest, "--out", tmp_path / "o.h5", "--length", 5000]
    )
    assert status == 2 and "row 1 (good.npy): 2000 points, shorter than one sample" in stderr


# --- manifests as people write them (issue 13, item 6) ---------------------------------------


def import_rows(directory: Path, text: bytes | str, *options) -> tuple[int, str, Path]:
    """Write manifest.csv (bytes as given, text as UTF-8) and import it: (status, stderr,
    the output path)."""
    manifest = directory / "manifest.csv"
    manifest.write_bytes(text if isinstance(text, bytes) else text.encode())
    out = directory / "out.h5"
    status, stdout, stderr = run(["import", "manifest", manifest, "--out", out, *options])
    assert stdout == ""
    return status, stderr, out


@pytest.mark.parametrize("delimiter", [",", ";"])
@pytest.mark.parametrize("bom", [b"", b"\xef\xbb\xbf"], ids=["utf8", "excel-bom"])
def test_a_spreadsheet_saved_manifest_imports(tmp_path, delimiter, bom):
    np.save(tmp_path / "a.npy", tone(5))
    np.save(tmp_path / "b.npy", tone(7))
    lines = [
        [" Path ", "LABEL", "Fs", " RPM", "Recording", "Bearing "],
        ["a.npy", "healthy", "1000", "600", "3", "6205"],
        ["b.npy", "Inner Race", "1000", "700", "", ""],
    ]
    text = "".join(delimiter.join(cells) + "\r\n" for cells in lines)  # Excel: CRLF
    status, stderr, out = import_rows(tmp_path, bom + text.encode())
    assert status == 0, stderr
    data = read_dataset(out)
    assert data.labels.tolist() == [0, 0, 1, 1]
    assert data.conditions["recording"][0].tolist() == [3, 3, 2, 2]  # id, else the row number
    assert data.conditions["rpm"][0].tolist() == [600, 600, 700, 700]
    np.testing.assert_allclose(data.signals[:2, 0].reshape(-1), tone(5), rtol=1e-6, atol=1e-7)


def test_text_recording_ids_are_numbered_and_kept_by_name(tmp_path):
    from datagen.baseline import load_healthy_baseline
    from diagnosis.groups import read_groups, recording_groups

    for name, frequency in (("h1", 5), ("inner", 7), ("h2", 6), ("outer", 8)):
        np.save(tmp_path / f"{name}.npy", tone(frequency))
    rows = [
        "h1.npy,healthy,1000,600,H_1",
        "inner.npy,inner,1000,600,inner.npy",
        "h2.npy,healthy,1000,600,H_2",
        "outer.npy,outer,1000,600,",  # the row number, as text among text ids
    ]
    status, stderr, out = import_rows(
        tmp_path, "\n".join(["path,label,fs,rpm,recording", *rows]) + "\n", "--bearing", "6205"
    )
    assert status == 0, stderr
    data = read_dataset(out, load_signals=False)
    assert data.conditions["recording"][0].tolist() == [1, 1, 2, 2, 3, 3, 4, 4]
    listed = json.loads(data.attrs["recordings"])
    assert [(e["recording"], e["name"], e["source"]) for e in listed] == [
        (1, "H_1", "h1.npy"),
        (2, "inner.npy", "inner.npy"),
        (3, "H_2", "h2.npy"),
        (4, "4", "outer.npy"),
    ]
    # a group table names them as written, or by their numbers
    table = tmp_path / "groups.csv"
    table.write_text("recording,group\nH_2,second healthy\ninner.npy,faulty\n4,faulty\n")
    assert recording_groups(read_groups(table), out) == {
        "second healthy": [3],
        "faulty": [2, 4],
        "ungrouped": [1],
    }
    # and so does datagen generate --background-recordings
    chosen = load_healthy_baseline(out, FS, bearing("6205"), ["y"], 500, ["H_2"], "drawn")
    assert chosen.recordings == (3,) and chosen.samples == (4, 5) and chosen.held_out == (0, 1)


def test_the_files_of_one_recording_id_are_joined_in_row_order(tmp_path):
    first, second, other = tone(5)[:1500], tone(9)[:1300], tone(3)
    for name, signal in (("a", first), ("b", second), ("x", other)):
        np.save(tmp_path / f"{name}.npy", signal)
    rows = ["a.npy,ball,1000,600,run 1", "x.npy,healthy,1000,600,", "b.npy,Ball,1000,600,run 1"]
    status, stderr, out = import_rows(
        tmp_path,
        "\n".join(["path,label,fs,rpm,recording,bearing", *rows]) + "\n",
        "--bearing",
        "6205",
    )
    assert status == 0, stderr
    data = read_dataset(out)
    assert data.conditions["recording"][0].tolist() == [1, 1, 2, 2]
    assert data.conditions["offset_s"][0].tolist() == [0, 1, 0, 1]
    joined = np.concatenate([first, second])[:2000]  # 2800 points: 2 samples, the rest dropped
    np.testing.assert_allclose(data.signals[:2, 0].reshape(-1), joined, rtol=1e-6, atol=1e-7)
    listed = json.loads(data.attrs["recordings"])
    assert [(e["name"], e["source"], e["samples"]) for e in listed] == [
        ("run 1", "a.npy + b.npy", 2),
        ("2", "x.npy", 2),
    ]


def _constant_csv(path: Path) -> None:
    path.write_text("accel\n" + "0.3\n" * N)


# (files to make: name -> signal or a function of the path, the rows, the row the error names,
# the expected message)
REFUSED = [
    (
        {"a.npy": tone(5), "b.npy": tone(6)},
        ["a.npy,ball,1000,600,7", "b.npy,inner,1000,600,7"],
        "row 2 (b.npy)",
        "recording '7' has label 'inner' here and 'ball' in row 1; the files of one recording "
        "share label, fs and rpm",
    ),
    (
        {"a.npy": tone(5), "b.npy": tone(6)},
        ["a.npy,ball,1000,600,B_7", "b.npy,ball,1000,700,B_7"],
        "row 2 (b.npy)",
        "recording 'B_7' has rpm 700 here and 600 in row 1",
    ),
    (
        {"a.npy": tone(5)},
        ["a.npy,healthy,1000,600,", "a.npy,inner,1000,600,"],
        "row 2 (a.npy)",
        "the same signal as row 1, labelled 'healthy' there and 'inner' here",
    ),
    (
        {"a.npy": tone(5), "b.npy": tone(6)},
        ["a.npy,outer,1000,600,1", "b.npy,outer,1000,600,2", "./a.npy,OR,1000,600,3"],
        "row 3 (./a.npy)",
        "the same signal as row 1: listed twice",
    ),
    (
        {"a.npy": tone(5), "zero.npy": np.zeros(N)},
        ["a.npy,healthy,1000,600,", "zero.npy,inner,1000,600,"],
        "row 2 (zero.npy)",
        "every value of the array is 0: a constant is no vibration signal",
    ),
    (
        {"a.npy": tone(5), "flat.csv": _constant_csv},
        ["a.npy,healthy,1000,600,", "flat.csv,inner,1000,600,"],
        "row 2 (flat.csv)",
        "every value of column 0 is 0.3 m/s^2: a constant is no vibration signal",
    ),
]


@pytest.mark.parametrize(("files", "rows", "row", "message"), REFUSED)
def test_recordings_that_cannot_be_right_are_refused(tmp_path, files, rows, row, message):
    for name, signal in files.items():
        signal(tmp_path / name) if callable(signal) else np.save(tmp_path / name, signal)
    before = set(tmp_path.iterdir())
    status, stderr, _ = import_rows(
        tmp_path, "\n".join(["path,label,fs,rpm,recording", *rows]) + "\n", "--bearing", "6205"
    )
    assert status == 2 and stderr.startswith("diagnosis: error: ") and stderr.count("\n") == 1
    assert f"manifest.csv {row}: " in stderr and message in stderr, stderr
    assert set(tmp_path.iterdir()) == before | {tmp_path / "manifest.csv"}


def test_a_column_named_twice_in_any_case_is_refused(tmp_path):
    np.save(tmp_path / "a.npy", tone(5))
    status, stderr, out = import_rows(
        tmp_path, "path,label,fs,rpm,Label\na.npy,healthy,1000,600,inner\n", "--bearing", "6205"
    )
    assert status == 2 and "header: column(s) label named more than once" in stderr
    assert not out.exists()


NO_TORCH = """
import importlib.abc, sys

class NoTorch(importlib.abc.MetaPathFinder):
    def find_spec(self, name, path=None, target=None):
        if name.partition(".")[0] == "torch":
            raise ModuleNotFoundError(f"{name} is blocked", name=name)  # as if not installed

sys.meta_path.insert(0, NoTorch())
from diagnosis.__main__ import main
status = main(sys.argv[1:])
assert "torch" not in sys.modules
sys.exit(status)
"""


def test_diagnosis_import_runs_without_torch(tmp_path):
    # torch blocked: diagnosis import imports none of it; another command says what it needs
    expected = make_all_formats(tmp_path)
    manifest = write_manifest(tmp_path, HEADER, *ROWS)
    out = tmp_path / "real.h5"
    root = str(Path(__file__).resolve().parent.parent)
    environment = {**os.environ, "PYTHONPATH": root}
    command = [sys.executable, "-c", NO_TORCH, "import", "manifest", manifest, "--out", out]
    done = subprocess.run(
        [str(arg) for arg in command], capture_output=True, text=True, env=environment
    )
    assert done.returncode == 0, done.stderr
    assert run(["import", "manifest", manifest, "--out", tmp_path / "with_torch.h5"])[0] == 0
    alike = read_dataset(out), read_dataset(tmp_path / "with_torch.h5")
    np.testing.assert_array_equal(alike[0].signals, alike[1].signals)  # the same import
    assert alike[0].label_names == alike[1].label_names and len(expected) == 5
    blocked = [sys.executable, "-c", NO_TORCH, "train", "--data", out, "--out", tmp_path / "run"]
    refused = subprocess.run(
        [str(arg) for arg in blocked], capture_output=True, text=True, env=environment
    )
    assert refused.returncode == 2 and "needs the diagnosis extra" in refused.stderr


def test_rows_without_a_label_import_as_unknown_after_the_classes(tmp_path):
    for name, frequency in (("a", 5), ("b", 7), ("c", 9)):
        np.save(tmp_path / f"{name}.npy", tone(frequency))
    manifest = write_manifest(
        tmp_path,
        "path,label,fs,rpm,bearing",
        "a.npy,,1000,600,6205",
        "b.npy, Unknown ,1000,600,",
        "c.npy,healthy,1000,600,",
    )
    out = tmp_path / "out.h5"
    status, _, stderr = run(["import", "manifest", manifest, "--out", out])
    assert status == 0, stderr
    assert "from 3 recordings (2 healthy, 4 unknown)" in stderr
    data = read_dataset(out, load_signals=False)
    assert data.label_names == [*LABEL_NAMES, "unknown"]
    assert data.labels.tolist() == [4, 4, 4, 4, 0, 0]
    recordings = json.loads(data.attrs["recordings"])
    assert [entry["label"] for entry in recordings] == ["unknown", "unknown", "healthy"]


def test_integer_counts_are_scaled_by_the_rows_sensitivity(tmp_path):
    counts = np.round(1000 * tone(5)).astype(np.int16)
    np.save(tmp_path / "counts.npy", counts)
    scipy.io.savemat(tmp_path / "counts.mat", {"acc": 2 * counts[:, None]})
    manifest = write_manifest(
        tmp_path,
        "path,label,fs,rpm,units,sensitivity,bearing",
        "counts.npy,healthy,1000,600,,0.002,6205",
        "counts.mat,inner,1000,600,g,0.5,",
    )
    out = tmp_path / "out.h5"
    status, _, stderr = run(["import", "manifest", manifest, "--out", out])
    assert status == 0, stderr
    signals = read_dataset(out).signals[:, 0].astype(np.float64)
    np.testing.assert_allclose(signals[:2].reshape(-1), 0.002 * counts, rtol=1e-6)
    np.testing.assert_allclose(
        signals[2:].reshape(-1), 0.5 * STANDARD_GRAVITY * 2 * counts, rtol=1e-6
    )
