"""What every command writes, as one digest per output file: the check that a change which
should not change any result (a refactor, a move of modules) changes none.

    python bench/fingerprint.py --work DIR

Runs, at small sizes and fixed seeds, each command a user runs end to end on the bundled CWRU
excerpt (`data/cwru_excerpt.h5`) and on small generated sets: `datagen simulate`, `generate`
(plain and `--match`), `compare`; `diagnosis train`, `evaluate`, `predict`, `ensemble`,
`benchmark`, `envelope` and `transfer`. Prints one line per output file, its path under the
work directory and the sha256 of its content, then one digest over them all. Run it before and
after a change with the same DIR (the outputs record their inputs' paths), on the same machine
and torch thread count (training is deterministic there), and compare the two lists.

Content, not bytes, where a file records when it was written: an HDF5 file's datasets and
attributes less ``created``; a JSON file less its wall times (the key ``seconds``); a
checkpoint's tensors and its metadata less the same key; a classical model
(``.skops``) its arrays and its schema, not the saving process's object ids; images are left out
(matplotlib's encoder is not part of the project). Everything else by its bytes. A benchmark
of the project's outputs, not a test.
"""

import argparse
import hashlib
import json
import re
import shlex
import subprocess
import sys
import zipfile
from pathlib import Path

import h5py
import numpy as np
import torch
from common import tool  # bench/common.py, beside this script

ROOT = Path(__file__).resolve().parent.parent
EXCERPT = ROOT / "data" / "cwru_excerpt.h5"
TIMES = {"seconds"}
"""Keys whose values are wall times, dropped from JSON content."""
IMAGES = {".png"}


COMMANDS = [
    "datagen simulate --config paper_er16k --fault compound --duration 0.3 --out {w}/simulate.h5",
    "datagen generate --config default --samples 40 --seed 1 --workers 1 --out {w}/plain.h5",
    "datagen generate --config generic --match {x} --samples 40 --seed 0 --workers 1"
    " --out {w}/matched.h5",
    "datagen compare {w}/matched.h5 {x} --out {w}/compare",
    "diagnosis train --data {w}/plain.h5 --out {w}/train --model wdcnn --input raw --epochs 2"
    " --threads 1",
    "diagnosis train --data {w}/plain.h5 --out {w}/train_rf --model rf",
    "diagnosis evaluate --model {w}/train --data {w}/plain.h5 --report {w}/evaluate.json"
    " --threads 1",
    "diagnosis predict --model {w}/train --data {w}/plain.h5 --out {w}/predictions.csv --threads 1",
    "diagnosis ensemble {w}/train {w}/train --out {w}/ensemble",
    "diagnosis benchmark --train {w}/plain.h5 --test {w}/plain.h5 --methods rf --snr 0"
    " --out {w}/benchmark",
    "diagnosis envelope --data {x} --out {w}/envelope",
    "diagnosis transfer --source {w}/matched.h5 --target {x} --out {w}/transfer --epochs 2"
    " --finetune-steps 20 --threads 1",
    "diagnosis predict --model {w}/transfer --data {x} --out {w}/recordings.csv --per-recording"
    " --threads 1",
]
"""The command lines, in order (later ones read earlier ones' outputs): {w} the work
directory, {x} the bundled excerpt."""


def commands(work: Path) -> list[list[str]]:
    """COMMANDS as argument lists, the console scripts of this environment."""
    lines = [
        line.format(w=shlex.quote(str(work)), x=shlex.quote(str(EXCERPT))) for line in COMMANDS
    ]
    return [[tool(words[0]), *words[1:]] for words in map(shlex.split, lines)]


def run(command: list) -> None:
    """Run a command line, echoing it to stderr, its output to stderr; stop on failure."""
    command = [str(part) for part in command]
    print("$ " + shlex.join(command), file=sys.stderr, flush=True)
    subprocess.run(command, check=True, stdout=sys.stderr)


def _without_times(value):
    if isinstance(value, dict):
        return {k: _without_times(v) for k, v in value.items() if k not in TIMES}
    if isinstance(value, list):
        return [_without_times(v) for v in value]
    return value


def _hdf5(path: Path, digest) -> None:
    with h5py.File(path, "r") as file:

        def visit(name, item):
            digest.update(name.encode())
            for key in sorted(item.attrs):
                if key != "created":
                    digest.update(key.encode() + repr(item.attrs[key]).encode())
            if isinstance(item, h5py.Dataset):
                digest.update(np.ascontiguousarray(item[()]).tobytes())

        visit("/", file)
        file.visititems(visit)


def _checkpoint(path: Path, digest) -> None:
    state = torch.load(path, map_location="cpu", weights_only=True)

    def visit(value, prefix=""):
        if isinstance(value, torch.Tensor):
            digest.update(prefix.encode() + value.numpy().tobytes())
        elif isinstance(value, dict):
            for key in sorted(value, key=str):
                if key not in TIMES:
                    visit(value[key], f"{prefix}/{key}")
        elif isinstance(value, list | tuple):
            for i, item in enumerate(value):
                visit(item, f"{prefix}[{i}]")
        else:
            digest.update(f"{prefix}={value!r}".encode())

    visit(state)


def _skops(path: Path, digest) -> None:
    """A skops file is a zip of arrays named by the saving process's object ids, and a schema
    that names them: the arrays by content (sorted), the schema with the ids masked."""
    with zipfile.ZipFile(path) as archive:
        arrays = []
        for name in archive.namelist():
            data = archive.read(name)
            if name.endswith(".npy"):
                arrays.append(hashlib.sha256(data).hexdigest())
            else:
                digest.update(name.encode() + re.sub(rb"\d{9,}", b"ID", data))
        digest.update("".join(sorted(arrays)).encode())


def content_digest(path: Path) -> str:
    """The sha256 of `path`'s content (module docstring)."""
    digest = hashlib.sha256()
    if path.suffix == ".h5":
        _hdf5(path, digest)
    elif path.suffix == ".json":
        content = _without_times(json.loads(path.read_text()))
        digest.update(json.dumps(content, sort_keys=True).encode())
    elif path.suffix == ".pt":
        _checkpoint(path, digest)
    elif path.suffix == ".skops":
        _skops(path, digest)
    else:
        digest.update(path.read_bytes())
    return digest.hexdigest()


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument(
        "--work", type=Path, required=True, help="work directory, the same for both runs"
    )
    work = parser.parse_args(argv).work
    work.mkdir(parents=True, exist_ok=True)
    for command in commands(work):
        run([*command, "--overwrite"])
    total = hashlib.sha256()
    for path in sorted(p for p in work.rglob("*") if p.is_file()):
        if path.suffix in IMAGES:
            continue
        name = path.relative_to(work).as_posix()
        value = content_digest(path)
        total.update(f"{name} {value}\n".encode())
        print(f"{value}  {name}")
    print(f"{total.hexdigest()}  (all)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
