"""One file, nothing else (issue 28 item 1): every reader refuses a dataset or MATLAB v7.3
file whose data lies elsewhere (external raw storage, virtual datasets, external links, soft
links through them), naming the file and the object, and a FIFO is refused before anything
opens it, so no read blocks. The file pointed at never reaches an output."""

import os
import shutil
import subprocess
import sys

import h5py
import numpy as np
import pytest

from datagen.io import DatasetError, read_dataset
from diagnosis.cli import main as diagnosis
from diagnosis.data import WindowDataset

from .test_baseline import generate, options, write_real
from .test_manifest import run as diagnosis_import
from .test_manifest import write_manifest


@pytest.fixture(scope="module")
def real(tmp_path_factory):
    return write_real(tmp_path_factory.mktemp("real") / "real.h5", seconds=2.0)


def _external(file, node, secret):
    data = node[()]
    secret.write_bytes(data.tobytes())
    del file["signals"]
    return file.create_dataset(
        "signals", data.shape, data.dtype, external=[(str(secret), 0, data.nbytes)]
    )


def _secret_file(node, secret):
    """`secret` (an HDF5 file) holding /signals: `node`'s values and attributes."""
    with h5py.File(secret, "w") as other:
        copy = other.create_dataset("signals", data=node[()])
        copy.attrs.update(node.attrs)


def _virtual(file, node, secret):
    _secret_file(node, secret)
    layout = h5py.VirtualLayout(node.shape, node.dtype)
    layout[...] = h5py.VirtualSource(str(secret), "signals", node.shape)
    del file["signals"]
    return file.create_virtual_dataset("signals", layout)


def _external_link(file, node, secret):
    _secret_file(node, secret)
    del file["signals"]
    file["signals"] = h5py.ExternalLink(str(secret), "/signals")


def _soft_link_out(file, node, secret):
    _secret_file(node, secret)
    del file["signals"]
    file["elsewhere"] = h5py.ExternalLink(str(secret), "/")
    file["signals"] = h5py.SoftLink("/elsewhere/signals")


CRAFTS = {  # how /signals takes its data from outside; the object and words the refusal names
    "external storage": (_external, "/signals uses external raw storage (points at "),
    "virtual dataset": (_virtual, "/signals is a virtual dataset (its sources lie in "),
    "external link": (_external_link, "/signals is an external link (points at "),
    "soft link out": (_soft_link_out, "/elsewhere is an external link (points at "),
}


def crafted(source, directory, how: str):
    """A copy of the dataset file `source` whose /signals is read from another file, by
    CRAFTS[how] (its own attributes kept, so that only the storage differs)."""
    target = directory / "crafted.h5"
    shutil.copyfile(source, target)
    with h5py.File(target, "r+") as file:
        node = file["signals"]
        attrs = dict(node.attrs)
        made = CRAFTS[how][0](file, node, directory / "secret.bin")
        if made is not None:
            made.attrs.update(attrs)
    return target


@pytest.mark.parametrize("how", CRAFTS)
def test_every_reader_refuses_data_kept_outside_the_file(how, real, tmp_path, capsys):
    path = crafted(real, tmp_path, how)
    fragment = CRAFTS[how][1]
    with pytest.raises(DatasetError, match=f"^{path}: {fragment}".replace("(", r"\(")):
        read_dataset(path)
    for argv in (
        ["inspect", "--verify", str(path)],
        ["inspect", str(path)],
        ["compare", str(real), str(path)],
    ):
        status, _, stderr = generate(argv)
        assert status == 2 and stderr.count("\n") == 1, (argv, stderr)
        assert fragment in stderr and str(path) in stderr, (argv, stderr)
    with pytest.raises(DatasetError, match=fragment.replace("(", r"\(")):
        WindowDataset(path, window=1000)
    run = tmp_path / "run"
    assert diagnosis(["train", "--data", str(path), "--out", str(run), "--model", "rf"]) == 2
    stderr = capsys.readouterr().err
    assert stderr.count("\n") == 1 and fragment in stderr and not run.exists(), stderr


@pytest.mark.parametrize("option", ["--match", "--background"])
def test_generate_never_copies_the_file_pointed_at(option, real, tmp_path):
    path = crafted(real, tmp_path, "external storage")
    out = tmp_path / "out.h5"
    argv = options(real, out)
    argv[argv.index(option) + 1] = str(path)
    status, _, stderr = generate(argv)
    assert status == 2 and stderr.count("\n") == 1, stderr
    assert "/signals uses external raw storage" in stderr, stderr
    assert not out.exists() and not any(p.name.startswith(".out") for p in tmp_path.iterdir())


def test_a_loader_worker_refuses_a_file_changed_to_point_outside(real, tmp_path):
    """The worker's own open checks too: the file may change after the metadata was read."""
    path = tmp_path / "data.h5"
    shutil.copyfile(real, path)
    windows = WindowDataset(path, window=1000)
    os.replace(crafted(real, tmp_path, "external storage"), path)
    with pytest.raises(DatasetError, match="/signals uses external raw storage"):
        windows[0]


def test_import_of_a_v73_mat_with_external_storage_is_refused(tmp_path):
    secret = tmp_path / "secret.bin"
    secret.write_bytes(np.linspace(-1, 1, 4000).tobytes())
    with h5py.File(tmp_path / "rec.mat", "w", userblock_size=512) as file:  # as MATLAB writes
        file.create_dataset("acc", (1, 4000), "<f8", external=[(str(secret), 0, 32000)])
    manifest = write_manifest(tmp_path, "path,label,fs,rpm", "rec.mat,healthy,12000,1750")
    out = tmp_path / "out.h5"
    status, _, stderr = diagnosis_import(["import", "manifest", manifest, "--out", out])
    assert status == 2 and stderr.count("\n") == 1, stderr
    assert "rec.mat: /acc uses external raw storage (points at " in stderr, stderr
    assert not out.exists()


READ = "import sys; from {module} import main; sys.exit(main(sys.argv[1:]))"


def run_with_timeout(module: str, *argv, timeout: float = 30.0) -> subprocess.CompletedProcess:
    """The command line of `module` in a subprocess: a read that blocks fails the test (the
    timeout) instead of hanging it."""
    command = [sys.executable, "-c", READ.format(module=module), *map(str, argv)]
    return subprocess.run(command, capture_output=True, text=True, timeout=timeout)


@pytest.mark.slow
def test_a_fifo_is_refused_before_it_is_opened(real, tmp_path, capsys):
    fifo = tmp_path / "pipe.h5"
    os.mkfifo(fifo)
    (tmp_path / "pipe.mat").symlink_to(fifo)
    manifest = write_manifest(tmp_path, "path,label,fs,rpm", "pipe.mat,healthy,12000,1750")
    for module, argv in (
        ("datagen.cli", ["inspect", "--verify", fifo]),
        ("diagnosis.importcli", ["import", "manifest", manifest, "--out", tmp_path / "o.h5"]),
    ):
        done = run_with_timeout(module, *argv)
        assert done.returncode == 2 and done.stderr.count("\n") == 1, done.stderr
        assert "is a FIFO (named pipe), not a regular file" in done.stderr, done.stderr
    for option in ("--match", "--background"):  # refused before, as "no such file"
        argv = options(real, tmp_path / "out.h5")
        argv[argv.index(option) + 1] = str(fifo)
        status, _, stderr = generate(argv)
        assert status == 2 and f"{fifo}: is a FIFO (named pipe), not a regular file" in stderr
    run = tmp_path / "run"
    assert diagnosis(["train", "--data", str(fifo), "--out", str(run)]) == 2
    assert "is a FIFO (named pipe), not a regular file" in capsys.readouterr().err


@pytest.mark.slow
def test_external_storage_on_a_fifo_never_blocks_verify(real, tmp_path):
    path = crafted(real, tmp_path, "external storage")
    os.remove(tmp_path / "secret.bin")
    os.mkfifo(tmp_path / "secret.bin")
    done = run_with_timeout("datagen.cli", "inspect", "--verify", path)
    assert done.returncode == 2 and "/signals uses external raw storage" in done.stderr
