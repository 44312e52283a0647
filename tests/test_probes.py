"""The twelve failures a new user's probes found (issue 21), each reproduced: an input written
over, two runs on one output, a damaged model or attribute used, outputs that cannot fit,
tracebacks, fault labels without a fault, a damaged partial file published, a legal name
refused late, and the smaller ones. docs/reliability.md lists them with what was observed."""

import os
import re
import signal
import struct
import subprocess
from pathlib import Path

import h5py
import numpy as np
import pytest
import torch

from datagen.cli import main as datagen
from datagen.config import MIN_DEFECT_PASSES, ConfigError, build_spec, load_config
from datagen.dataset import write_range
from datagen.generator import dataset_spec
from datagen.geometry import bearing, characteristic_frequencies
from datagen.io import (
    DatasetError,
    DatasetWriter,
    OutputBusyError,
    partial_path,
    partial_progress,
    read_dataset,
    write_dataset,
)
from datagen.resources import bundled_config_names, config_path
from diagnosis.checkpoint import TORCH_FILE, CheckpointError, load_checkpoint
from diagnosis.cli import main as diagnosis

from .conftest import rewritten
from .test_dataset import content
from .test_reliability import (
    KILL_RUN,
    KILL_SAMPLES,
    TINY,
    assert_same_dataset,
    chunk_spans,
    corrupted_copy,
    generate_command,
    interrupted_partial,
    refused,
    rows_written,
    started_writing,
    train_model,
)

# --- 2, 10: two runs on one --out; SIGTERM ---------------------------------------------------


@pytest.fixture(scope="module")
def uninterrupted(tmp_path_factory):
    """The KILL_RUN dataset written in one go."""
    path = tmp_path_factory.mktemp("uninterrupted") / "data.h5"
    return write_range(dataset_spec(load_config(None, KILL_RUN)), path, 0, 0, KILL_SAMPLES)


@pytest.mark.slow
def test_a_second_run_on_a_busy_output_is_refused_naming_the_process(
    uninterrupted, tmp_path, capsys
):
    """Before: the second run took the first's locked partial file for one killed mid-write,
    deleted it and wrote its own seed, and the first then renamed that to the final name."""
    out, partial = tmp_path / "k.h5", partial_path(tmp_path / "k.h5")
    first = subprocess.Popen(
        generate_command(out, "--resume"), stdout=subprocess.PIPE, stderr=subprocess.PIPE
    )
    assert started_writing(first, partial) and rows_written(first, partial)
    for options in (["--seed", "6", "--resume"], ["--seed", "6", "--overwrite"], []):
        argv = [*generate_command(out)[3:], *options]
        message = refused(datagen, argv, capsys, f"{partial} is in use by process {first.pid}")
        assert "pass --overwrite" not in message  # no option helps while the run lasts
    _, stderr = first.communicate(timeout=120)
    assert first.returncode == 0, stderr
    assert_same_dataset(out, uninterrupted)  # seed 0, the first run's own


def test_the_writer_itself_refuses_a_partial_file_another_writer_holds(tmp_path):
    """The lock, not only the command's check: a run that passed the check a moment before
    another started is refused too."""
    spec = dataset_spec(load_config(None, TINY), "--set")
    out = tmp_path / "data.h5"
    options = dict(
        n_samples=8,
        channels=["x"],
        length=10,
        fs=1000.0,
        label_names=["healthy"],
        condition_units={},
        config_toml="",
        bearing=spec.nominal.geometry,
    )
    holder = DatasetWriter(out, **options)
    with pytest.raises(OutputBusyError, match=f"in use by process {os.getpid()}"):
        DatasetWriter(out, resume=True, **options)
    holder.write(0, np.ones((8, 1, 10)), np.zeros(8, dtype=int), {})
    holder.finish()
    assert read_dataset(out).shape == (8, 1, 10)


@pytest.mark.slow
def test_sigterm_says_what_was_kept_and_that_resume_continues(uninterrupted, tmp_path, capsys):
    """Before: SIGTERM ended generate with no word (status -15)."""
    out, partial = tmp_path / "data.h5", partial_path(tmp_path / "data.h5")
    process = subprocess.Popen(
        generate_command(out), stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True
    )
    assert started_writing(process, partial) and rows_written(process, partial)
    process.send_signal(signal.SIGTERM)
    _, stderr = process.communicate(timeout=60)
    assert process.returncode == 143, stderr
    match = re.fullmatch(
        rf"datagen: terminated \(SIGTERM\): (\d+) of {KILL_SAMPLES} samples kept in \S+; "
        r"continue with the same command and --resume\n",
        stderr,
    )
    assert match, stderr
    assert partial_progress(partial) == (int(match[1]), KILL_SAMPLES)
    assert datagen(generate_command(out, "--resume")[3:]) == 0
    assert_same_dataset(out, uninterrupted)


# --- 4: the attributes that give the values their meaning -----------------------------------


@pytest.fixture(scope="module")
def small(tmp_path_factory):
    out = tmp_path_factory.mktemp("small") / "small.h5"
    assert datagen(["generate", *[f"--set={o}" for o in TINY], "--out", str(out)]) == 0
    return out


def replaced_copy(path: Path, old: bytes, new: bytes, occurrence: int, target: Path) -> Path:
    """A copy of `path` whose `occurrence`-th `old` bytes are `new` (as long)."""
    data = bytearray(path.read_bytes())
    offset = -1
    for _ in range(occurrence + 1):
        offset = data.index(old, offset + 1)
    data[offset : offset + len(old)] = new
    target.write_bytes(bytes(data))
    return target


def damaged_attributes(path: Path, folder: Path) -> list[Path]:
    """Copies of `path` with one byte of the `fs` attribute changed (12000 -> 12032 Hz) or a
    letter of a class name (in label_names, and in the config)."""
    copies = [
        replaced_copy(
            path, struct.pack("<d", 12000.0), struct.pack("<d", 12032.0), 0, folder / "fs.h5"
        )
    ]
    for occurrence in range(path.read_bytes().count(b"healthy")):
        copies.append(
            replaced_copy(
                path, b"healthy", b"hea1thy", occurrence, folder / f"label{occurrence}.h5"
            )
        )
    return copies


def test_a_changed_attribute_byte_is_detected_on_every_read(small, tmp_path, capsys):
    """Before: `inspect --verify` reported OK for fs 25664 Hz or a class 'kompound'."""
    copies = damaged_attributes(small, tmp_path)
    assert len(copies) >= 3  # fs, label_names, the config's classes
    for copy in copies:
        with pytest.raises(DatasetError, match=f"{copy}: metadata checksum mismatch"):
            read_dataset(copy, load_signals=False)
        for argv in (["inspect", copy], ["inspect", "--verify", copy]):
            refused(datagen, argv, capsys, f"{copy}: metadata checksum mismatch")


# --- 8: --resume verifies what the partial file holds ----------------------------------------


def test_resume_re_simulates_a_sample_damaged_in_the_partial_file(small, tmp_path, capsys):
    """Before: --resume exited 0 and renamed the damaged partial file to the final name."""
    out = tmp_path / "data.h5"
    partial = interrupted_partial(out)
    offset, size = chunk_spans(partial)[1]
    damaged = corrupted_copy(partial, offset + size // 2, tmp_path / "copy")
    os.replace(damaged, partial)
    argv = ["generate", *[f"--set={o}" for o in TINY], "--out", str(out), "--resume"]
    assert datagen(argv) == 0
    assert "resumed after 2, " in capsys.readouterr().out
    assert_same_dataset(out, small)


def test_resume_starts_afresh_where_the_labels_of_the_partial_are_damaged(small, tmp_path):
    out = tmp_path / "data.h5"
    partial = interrupted_partial(out)
    with h5py.File(partial, "r") as file:
        info = file["labels"].id.get_chunk_info(0)
    os.replace(corrupted_copy(partial, info.byte_offset, tmp_path / "copy"), partial)
    spec = dataset_spec(load_config(None, TINY), "--set")
    write_range(spec, out, 0, 0, 8, resume=True)
    assert content(out) == content(small)


# --- 9: a legal name is never refused late ---------------------------------------------------


@pytest.mark.parametrize("length", [246, 247, 251, 255])
def test_an_output_name_of_up_to_255_bytes_is_written(length, tmp_path, capsys):
    """Before: names of 247-255 bytes failed after all the work, at the partial file."""
    name = "é" * ((length - 3) // 2) + "x" * ((length - 3) % 2) + ".h5"
    assert len(name.encode()) == length
    out = tmp_path / name
    argv = ["generate", *[f"--set={o}" for o in TINY], "--samples", "2", "--out", str(out)]
    assert datagen(argv) == 0, capsys.readouterr().err
    assert read_dataset(out).shape[0] == 2 and sorted(tmp_path.iterdir()) == [out]
    assert len(os.fsencode(partial_path(out).name)) <= 255
    assert partial_path(out) != partial_path(tmp_path / ("y" + name[1:]))


def test_a_name_too_long_or_an_unwritable_folder_is_refused_before_any_work(tmp_path, capsys):
    argv = ["generate", *[f"--set={o}" for o in TINY], "--samples", "100000", "--out"]
    refused(datagen, [*argv, tmp_path / ("x" * 253 + ".h5")], capsys, "at most 255 are allowed")
    locked = tmp_path / "locked"
    locked.mkdir()
    locked.chmod(0o500)
    try:
        if os.access(locked, os.W_OK):  # root writes anywhere
            pytest.skip("this user may write into a read-only folder")
        refused(datagen, [*argv, locked / "out.h5"], capsys, "is not writable")
    finally:
        locked.chmod(0o700)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["locked"]


def test_a_temporary_output_name_fits_too(tmp_path):
    from datagen.io import atomic_output

    out = tmp_path / ("r" * 250 + ".csv")
    with atomic_output(out) as temporary:
        assert len(os.fsencode(temporary.name)) <= 255
        temporary.write_text("done")
    assert out.read_text() == "done"


# --- 3, 6: a damaged model file ---------------------------------------------------------------


@pytest.fixture(scope="module")
def network(small, tmp_path_factory):
    """A small neural model of the small file: its run directory."""
    run = tmp_path_factory.mktemp("network") / "run"
    options = ["--model", "wdcnn", "--epochs", "1", "--threads", "1"]
    assert train_model(small, run, *options) == 0
    return run


def test_one_flipped_weight_byte_is_refused_naming_the_file(network, small, tmp_path, capsys):
    """Before: 80 of 80 predictions changed, exit 0, a normal report."""
    state = torch.load(network / TORCH_FILE, weights_only=True)["state_dict"]
    largest = max(state.values(), key=lambda tensor: tensor.numel())
    stored = largest.contiguous().reshape(-1).view(torch.uint8).numpy().tobytes()
    model = tmp_path / TORCH_FILE
    offset = (network / TORCH_FILE).read_bytes().index(stored) + len(stored) // 2
    corrupted_copy(network / TORCH_FILE, offset, model)
    for command in ("evaluate", "predict"):
        argv = [command, "--model", model, "--data", small]
        refused(diagnosis, argv, capsys, f"{model}: the model does not match its checksum")
    with pytest.raises(CheckpointError, match="damaged"):
        load_checkpoint(model)


def test_a_model_file_without_a_checksum_is_still_loaded(network, tmp_path):
    content = torch.load(network / TORCH_FILE, weights_only=True)
    del content["checkpoint_sha256"]  # as written before the checksum
    torch.save(content, tmp_path / TORCH_FILE)
    assert load_checkpoint(tmp_path).meta == load_checkpoint(network).meta


def test_a_truncated_model_file_is_refused_naming_the_file(network, small, tmp_path, capsys):
    """Before: [Errno 22] Invalid argument, naming no file, exit 1."""
    model = tmp_path / TORCH_FILE
    whole = (network / TORCH_FILE).read_bytes()
    for size in (20000, len(whole) // 2, 100):
        model.write_bytes(whole[:size])
        refused(diagnosis, ["evaluate", "--model", model, "--data", small], capsys, f"{model}: ")


# --- 5: outputs that cannot fit --------------------------------------------------------------


@pytest.mark.parametrize(
    ("options", "expected"),
    [
        (["--samples", "1000000000000"], "needs about 205 PB on disk"),
        (["--set", "simulation.fs=1e9"], "needs about 800 GB on disk"),
        (["--set", "simulation.fs=1e9", "--samples", "1"], "of memory while it is simulated"),
        (["--set", "simulation.duration=1e5", "--samples", "1"], "of memory while it is"),
    ],
)
def test_a_run_that_cannot_fit_is_refused_with_the_estimate_before_any_work(
    options, expected, tmp_path, capsys, monkeypatch
):
    """Before: a 200 PB file was started with 76 GB free; fs 1e9 failed after 26 s with a
    traceback and a partial file that blocked the next run."""
    monkeypatch.setattr("datagen.budget.free_disk", lambda _: 76 * 10**9)
    monkeypatch.setattr("datagen.budget.free_memory", lambda: 16 * 10**9)
    argv = ["generate", *options, "--workers", "1", "--out", tmp_path / "k.h5"]
    message = refused(datagen, argv, capsys, f"{tmp_path / 'k.h5'}: ", expected)
    assert " are free" in message or " are available" in message
    assert list(tmp_path.iterdir()) == []


def test_simulate_checks_the_memory_of_its_run_too(tmp_path, capsys, monkeypatch):
    monkeypatch.setattr("datagen.budget.free_memory", lambda: 16 * 10**9)
    argv = ["simulate", "--fault", "healthy", "--fs", "1e9", "--out", tmp_path / "s.h5"]
    refused(datagen, argv, capsys, "of memory while it is simulated", "16 GB are available")
    assert list(tmp_path.iterdir()) == []


# --- 6: tracebacks ---------------------------------------------------------------------------


def test_a_record_of_no_point_is_an_input_error_naming_the_key(tmp_path, capsys):
    """Before: simulate raised a ValueError (a traceback), generate gave h5py's message."""
    for command in (["simulate", "--fault", "healthy"], ["generate"]):
        argv = [*command, "--set", "simulation.duration=1e-6", "--out", tmp_path / "x.h5"]
        refused(datagen, argv, capsys, "simulation.duration 1e-06 s", "holds no sample point")
    assert list(tmp_path.iterdir()) == []


@pytest.mark.parametrize("seed", [2**64, 1180591620717411303424, -1])
def test_a_seed_outside_64_bits_is_an_input_error_naming_the_key(seed, tmp_path, capsys):
    """Before: any seed >= 2**64 was a TypeError from h5py."""
    argv = ["generate", "--set", f"dataset.seed={seed}", "--out", tmp_path / "x.h5"]
    refused(datagen, argv, capsys, "dataset.seed must be in [0, 2**64 - 1]", str(seed))
    assert list(tmp_path.iterdir()) == []


def test_the_largest_seed_is_written_and_read_back(tmp_path):
    out = tmp_path / "x.h5"
    argv = ["generate", *[f"--set={o}" for o in TINY], "--samples", "2", "--out", out]
    assert datagen([*map(str, argv), "--seed", str(2**64 - 1)]) == 0
    assert read_dataset(out).seed == 2**64 - 1


# --- 7: a fault label needs the fault's impacts in the record ---------------------------------


def test_a_fault_whose_record_holds_no_impact_is_refused_with_the_reason(tmp_path, capsys):
    """Before: --fault outer at 1 rpm was bit-identical to --fault healthy, and generate
    with randomize.rpm = [1, 2] labelled such samples as faults."""
    out = tmp_path / "x.h5"
    argv = ["simulate", "--fault", "outer", "--rpm", "1", "--duration", "1", "--out", out]
    refused(datagen, argv, capsys, "operating.rpm 1", "the outer defect is struck at", "2 impacts")
    argv = ["generate", "--set", "randomize.rpm=[1, 2]", "--out", out]
    refused(datagen, argv, capsys, "randomize.rpm low 1", "at least 2 impacts")
    assert list(tmp_path.iterdir()) == []


def test_the_fewest_impacts_accepted_are_two_of_the_slowest_defect():
    geometry = bearing("ER-16K")
    rates = characteristic_frequencies(geometry, 1500 / 60)
    duration = MIN_DEFECT_PASSES / rates["bpfo"]  # outer is slower than the ball's 2 BSF here
    for fault in ("outer", "compound"):
        sections = load_config(None, ["operating.rpm=1500", f"simulation.duration={duration}"])
        build_spec(sections, fault)
        sections["simulation"]["duration"] = duration * 0.99
        with pytest.raises(ConfigError, match="the outer defect is struck"):
            build_spec(sections, fault)
    build_spec(sections, "healthy")  # no defect, no minimum
    build_spec(sections, "ball")  # struck at 2 BSF, faster


def test_the_shipped_configs_hold_the_impacts_of_every_class():
    for name in bundled_config_names():
        dataset_spec(load_config(config_path(name)), name)


# --- 10: a TOML file with a byte order mark ---------------------------------------------------


def test_a_toml_file_with_a_byte_order_mark_is_read(tmp_path):
    """Before: 'Invalid statement at line 1, column 1'."""
    path = tmp_path / "bom.toml"
    path.write_bytes("\ufeff[operating]\nrpm = 1600.0\n".encode())
    assert load_config(path)["operating"]["rpm"] == 1600.0
    path.write_bytes(b"[operating]\nrpm = \xff\n")
    with pytest.raises(ConfigError, match=f"{path}: not UTF-8 text"):
        load_config(path)


# --- 1: no command writes over a file a manifest lists ---------------------------------------


def test_import_manifest_never_writes_over_a_recording_it_lists(tmp_path, capsys, monkeypatch):
    """Before: `import manifest m.csv --out KATData0_label1.npy --overwrite` exited 0 and the
    recording became an HDF5 file; only the CSV was protected."""
    recordings = tmp_path / "recordings"
    recordings.mkdir()
    for label in (0, 1):
        np.save(recordings / f"KATData0_label{label}.npy", np.sin(np.arange(4000) / (3.0 + label)))
    (recordings / "m.csv").write_text(
        "path,label,fs,rpm,bearing\n"
        "KATData0_label0.npy,healthy,2000,1500,6205\n"
        "KATData0_label1.npy,outer,2000,1500,6205\n"
    )
    os.link(recordings / "KATData0_label0.npy", tmp_path / "hard.npy")
    os.symlink(recordings / "KATData0_label1.npy", tmp_path / "soft.npy")
    before = {path: path.read_bytes() for path in recordings.iterdir()}
    monkeypatch.chdir(recordings)
    for out, row in (
        ("KATData0_label1.npy", 2),  # relative to the working folder, as typed
        (recordings / "KATData0_label0.npy", 1),
        (tmp_path / "hard.npy", 1),  # the same inode
        (tmp_path / "soft.npy", 2),  # the same file through a link
    ):
        argv = ["import", "manifest", "m.csv", "--out", out, "--overwrite"]
        refused(diagnosis, argv, capsys, "is the input FILE.csv row", f"row {row} ")
    assert {path: path.read_bytes() for path in recordings.iterdir()} == before
    argv = ["import", "manifest", "m.csv", "--out", tmp_path / "data.h5", "--length", "1000"]
    assert diagnosis([str(arg) for arg in argv]) == 0
    assert read_dataset(tmp_path / "data.h5").shape == (8, 1, 1000)


# --- 10: one label vocabulary; a model's band the data lacks ---------------------------------


@pytest.fixture(scope="module")
def forest(small, tmp_path_factory):
    run = tmp_path_factory.mktemp("forest") / "rf"
    assert train_model(small, run) == 0
    return run


@pytest.mark.slow
def test_evaluate_reads_the_label_aliases_the_importer_accepts(small, forest, tmp_path, capsys):
    """Before: a file labelled 'Normal' / 'OR' was scored as two classes unknown to the model."""
    data = read_dataset(small)
    renamed = tmp_path / "renamed.h5"
    write_dataset(
        renamed,
        data.signals,
        fs=data.fs,
        labels=data.labels,
        label_names=["Normal", "OR"],  # healthy, outer
        channels=data.channels,
        conditions=data.conditions,
        config_toml=data.config,
        bearing=data.bearing,
    )
    reports = []
    for path in (small, renamed):
        assert diagnosis(["evaluate", "--model", str(forest), "--data", str(path)]) == 0
        reports.append(capsys.readouterr().out)
    assert "unknown to the model" not in reports[1] and reports[1] == reports[0]


@pytest.mark.slow
def test_a_model_of_a_higher_rate_warns_of_the_band_the_data_lacks(small, tmp_path, capsys):
    """Before: a 48 kHz model applied to 12 kHz data said nothing of the empty upper band."""
    fast = tmp_path / "fast.h5"
    options = [f"--set={o}" for o in TINY] + ["--set=simulation.fs=24000"]
    assert datagen(["generate", *options, "--out", str(fast)]) == 0
    assert train_model(fast, tmp_path / "run") == 0
    capsys.readouterr()
    for command in ("evaluate", "predict"):
        argv = [command, "--model", str(tmp_path / "run"), "--data", str(small)]
        assert diagnosis(argv) == 0
        assert (
            f"warning: {small} is sampled at 12000 Hz, the model at 24000 Hz: the file holds "
            "nothing from 6000 to 12000 Hz"
        ) in capsys.readouterr().err
    assert diagnosis(["predict", "--model", str(tmp_path / "run"), "--data", str(fast)]) == 0
    assert "warning" not in capsys.readouterr().err


def test_a_neural_model_of_another_bearing_is_refused_unless_asked(
    network, small, tmp_path, capsys
):
    """Before: a model trained on one bearing scored a file of another without a word."""
    data = read_dataset(small)
    other = rewritten(small, tmp_path / "6203.h5", bearing=bearing("6203"))
    trained = f"{network / TORCH_FILE} was made for bearing {data.bearing.name} at 12000 Hz"
    for command in ("evaluate", "predict"):
        argv = [command, "--model", network, "--data", other]
        refused(diagnosis, argv, capsys, trained, f"{other} is bearing 6203-2RS at 12000 Hz")
        assert diagnosis([str(arg) for arg in argv] + ["--other-bearing"]) == 0
        assert f"warning: {trained}" in capsys.readouterr().err
