"""Issue 28's datagen failures: config values that passed the checks and failed mid-run (a
traceback, a partial file that refused the next run), `datagen compare` on windows too short
for its front end, a full disk during `datagen generate`, and a Ctrl-C while a command line
still imports its modules."""

import errno
import signal
import subprocess
import sys

import pytest

from datagen import dataset as generation
from datagen.cli import main as datagen
from datagen.integrator import SimulationError
from datagen.io import DatasetWriter, partial_path, partial_progress

from .test_dataset import content
from .test_match import real_like
from .test_reliability import TINY

GENERATE = ["generate", *[f"--set={o}" for o in TINY], "--workers", "1"]


@pytest.fixture(scope="module")
def reference(tmp_path_factory):
    """An uninterrupted run of GENERATE."""
    out = tmp_path_factory.mktemp("reference") / "data.h5"
    assert datagen([*GENERATE, "--out", str(out)]) == 0
    return out


@pytest.mark.parametrize(
    "setting, message",
    [
        (
            "randomize.rpm=[1e300, 1e308]",
            "randomize.rpm must be in (0, 1e+06], got [1e+300, 1e+308]",
        ),
        ("simulation.settle=1e308", "simulation.settle must be in [0, 3600] s, got 1e+308"),
        ("operating.rpm=1e308", "operating.rpm must be in (0, 1e+06] rev/min, got 1e+308"),
        (
            "randomize.speed_fluctuation_frequency=[1e300, 1e308]",
            "randomize.speed_fluctuation_frequency must stay below fs/2 = 6000.0 Hz, got ",
        ),
    ],
)
def test_a_value_that_overflowed_mid_run_is_refused_naming_the_key(
    setting, message, reference, tmp_path, capsys
):
    out = tmp_path / "data.h5"
    assert datagen([*GENERATE, "--set", setting, "--out", str(out)]) == 2
    stderr = capsys.readouterr().err
    assert stderr.count("\n") == 1 and message in stderr, stderr
    assert list(tmp_path.iterdir()) == []
    assert datagen([*GENERATE, "--out", str(out)]) == 0  # the next, correct run
    assert content(out) == content(reference)


def test_a_sample_that_fails_leaves_no_partial_file_to_refuse_the_next_run(
    reference, tmp_path, capsys, monkeypatch
):
    """A failure --resume would meet again (samples are pure functions of config, seed and
    index) deletes the partial file rather than keeping it for a resume."""
    sample = generation.generate_sample

    def failing(spec, seed, index):
        if index == 3:
            raise SimulationError("non-finite state at sample 3")
        return sample(spec, seed, index)

    monkeypatch.setattr(generation, "generate_sample", failing)
    out = tmp_path / "data.h5"
    assert datagen([*GENERATE, "--out", str(out)]) == 1
    assert capsys.readouterr().err == "datagen: error: non-finite state at sample 3\n"
    assert list(tmp_path.iterdir()) == []
    monkeypatch.setattr(generation, "generate_sample", sample)
    assert datagen([*GENERATE, "--out", str(out)]) == 0
    assert content(out) == content(reference)


@pytest.mark.parametrize(
    "error",
    [
        OSError(errno.ENOSPC, "No space left on device"),
        RuntimeError(  # as h5py reports HDF5's failed write
            "Unable to flush file (file write failed: time = ..., filename = 'x', file "
            "descriptor = 4, errno = 28, error message = 'No space left on device', ...)"
        ),
    ],
)
def test_a_full_disk_is_one_line_and_the_partial_file_resumes(
    error, reference, tmp_path, capsys, monkeypatch
):
    write = DatasetWriter.write

    def filling(self, start, *rows):
        if start >= 4:
            raise error
        return write(self, start, *rows)

    monkeypatch.setattr(DatasetWriter, "write", filling)
    out = tmp_path / "data.h5"
    assert datagen([*GENERATE, "--out", str(out)]) == 1
    partial = partial_path(out)
    assert capsys.readouterr().err == (
        f"datagen: error: --out {str(out)!r}: no space left on the disk; the partial file "
        f"{partial} (4 of 8 samples) is kept: free disk space, then continue with the same "
        "command and --resume\n"
    )
    assert partial_progress(partial) == (4, 8) and not out.exists()
    monkeypatch.setattr(DatasetWriter, "write", write)
    assert datagen([*GENERATE, "--out", str(out), "--resume"]) == 0
    assert content(out) == content(reference)


def test_compare_of_windows_shorter_than_two_revolutions_names_the_option(tmp_path, capsys):
    """A 600-point sample at 12 kHz is 1.5 revolutions at 1500 rpm: the front end's speed
    search needs 2 (the traceback of its ValueError before)."""
    sim, real = tmp_path / "sim.h5", tmp_path / "real.h5"
    options = ["simulation.duration=0.05", "bearing.name='6205'", "randomize.rpm=[1500, 1600]"]
    argv = [*GENERATE, *[f"--set={o}" for o in options], "--out", str(sim)]
    assert datagen(argv) == 0
    real_like(real, labels={"healthy": 1797.0, "inner": 1772.0, "outer": 1750.0})
    capsys.readouterr()
    assert datagen(["compare", str(sim), str(real), "--out", str(tmp_path / "cmp")]) == 2
    stderr = capsys.readouterr().err
    assert stderr.count("\n") == 1, stderr
    assert "windows of 600 points hold fewer than 2 revolutions at 15" in stderr, stderr
    assert (
        "the simulated file's samples hold 600 points: generate longer ones "
        "(simulation.duration); the real file's samples hold 600 points: import it with a "
        "larger --length\n"
    ) in stderr, stderr
    assert not (tmp_path / "cmp").exists()


SLOW_IMPORT = """
import importlib.abc, sys, time

class Slow(importlib.abc.MetaPathFinder):
    def find_spec(self, name, path=None, target=None):
        if name == {module!r}:
            print("importing", flush=True)
            time.sleep(60)
        return None

sys.meta_path.insert(0, Slow())
from {entry} import main
sys.exit(main({argv!r}))
"""


@pytest.mark.slow
@pytest.mark.parametrize(
    "entry, module, argv, prog",
    [
        ("datagen.__main__", "h5py", ["inspect", "x.h5"], "datagen"),
        ("diagnosis.__main__", "torch", ["train", "--help"], "diagnosis"),
        ("diagnosis.__main__", "numpy", ["import", "--help"], "diagnosis"),
    ],
)
def test_ctrl_c_while_the_command_line_imports_is_one_line_and_130(entry, module, argv, prog):
    """The import is held up (a finder that sleeps) and the Ctrl-C sent inside it."""
    code = SLOW_IMPORT.format(module=module, entry=entry, argv=argv)
    process = subprocess.Popen(
        [sys.executable, "-c", code], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True
    )
    try:
        assert process.stdout.readline() == "importing\n"
        process.send_signal(signal.SIGINT)
        stdout, stderr = process.communicate(timeout=30)
    finally:
        process.kill()
    assert process.returncode == 130, stderr
    assert stderr == f"{prog}: interrupted while starting\n" and stdout == ""
