"""Shared fixtures: the reference paper's operating point and defects; small generated
datasets for the diagnosis tests."""

import os
from pathlib import Path

import pytest

from datagen.config import load_config
from datagen.dataset import write_range
from datagen.defects import BallDefect, InnerRaceDefect, OuterRaceDefect
from datagen.generator import dataset_spec
from datagen.geometry import bearing
from datagen.io import read_dataset, write_dataset
from datagen.spec import OperatingPoint

PAPER_OUTER = OuterRaceDefect(width=1.2e-3, depth=0.25e-3)
PAPER_INNER = InnerRaceDefect(width=1.2e-3, depth=0.25e-3)
PAPER_BALL = BallDefect(diameter=1.2e-3)

FAULT_CASES = {
    "healthy": (),
    "outer": (PAPER_OUTER,),
    "inner": (PAPER_INNER,),
    "ball": (PAPER_BALL,),
    "compound": (PAPER_BALL, PAPER_OUTER),
}


@pytest.fixture(scope="session")
def er16k():
    return bearing("ER-16K")


@pytest.fixture(scope="session")
def paper_point():
    return OperatingPoint(rpm=1750, load=50)


# Small generated datasets for the diagnosis tests.

SMALL_DATA = [
    "simulation.duration=0.3",
    "simulation.fs=12000",
    "simulation.settle=0.1",
    'dataset.classes=["healthy", "inner", "outer"]',
    "randomize.snr_db=[25.0, 35.0]",
    "randomize.outer_width=[1.0e-3, 1.5e-3]",
    "randomize.inner_width=[1.0e-3, 1.5e-3]",
]
"""Short (0.3 s at 12 kHz), clean (25-35 dB) records of three classes with clear defects."""
TRAIN_SPEEDS = (1200.0, 1800.0)
TEST_SPEEDS = (1850.0, 2100.0)
"""The test file's speeds lie above every training speed."""
WINDOW = 1024
CLASSES = ["healthy", "inner", "outer"]


def generated(tmp_path_factory, name: str, samples: int, seed: int, speeds) -> Path:
    """A small generated dataset (SMALL_DATA at `speeds` rpm), made once per test session."""
    path = tmp_path_factory.getbasetemp() / "diagnosis-data" / f"{name}.h5"
    if not path.exists():
        path.parent.mkdir(exist_ok=True)
        overrides = [*SMALL_DATA, f"randomize.rpm=[{speeds[0]}, {speeds[1]}]"]
        write_range(dataset_spec(load_config(None, overrides), "--set"), path, seed, 0, samples)
    return path


@pytest.fixture(scope="session")
def train_file(tmp_path_factory):
    """90 samples at 1200-1800 rpm."""
    return generated(tmp_path_factory, "train", 90, 0, TRAIN_SPEEDS)


@pytest.fixture(scope="session")
def test_file(tmp_path_factory):
    """30 samples of another seed at 1850-2100 rpm."""
    return generated(tmp_path_factory, "test", 30, 1, TEST_SPEEDS)


@pytest.fixture(scope="module")
def one_torch_thread():
    """One intra-op thread: the models are small, and the CPUs are shared. OMP_NUM_THREADS=1
    makes it the default of the commands run in the module too (diagnosis/threads.py)."""
    import torch  # only the diagnosis tests need it

    threads, variable = torch.get_num_threads(), os.environ.get("OMP_NUM_THREADS")
    torch.set_num_threads(1)
    os.environ["OMP_NUM_THREADS"] = "1"
    yield
    torch.set_num_threads(threads)
    if variable is None:
        del os.environ["OMP_NUM_THREADS"]
    else:
        os.environ["OMP_NUM_THREADS"] = variable


REPORT_KEYS = [  # the keys of an evaluation report, in order
    "balanced_accuracy",
    "false_alarm_rate",
    "accuracy",
    "macro_f1",
    "labels",
    "confusion",
    "per_class",
    "by_condition",
    "by_group",
]
DATASET_REPORT_KEYS = [*REPORT_KEYS, "recordings"]
"""The keys of a report of a dataset file (evaluate, transfer, validation): the decisions per
recording after the window-level ones."""


def rewritten(source, path, **changes):
    """The dataset file `source` written again to `path` with the `write_dataset` arguments in
    `changes` replaced (fs, bearing, signals, ...): a file that differs in one field."""
    data = read_dataset(source)
    fields = {
        "fs": data.fs,
        "labels": data.labels,
        "label_names": data.label_names,
        "channels": data.channels,
        "conditions": data.conditions,
        "config_toml": data.config,
        "bearing": data.bearing,
    }
    write_dataset(path, changes.pop("signals", data.signals), **{**fields, **changes})
    return path
