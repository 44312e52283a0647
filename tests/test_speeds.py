"""Each recording's shaft speed from its whole length (diagnosis/speeds.py): a shaft comb off
the stated speed comes back to a tenth of a hertz and reaches every window of its recording,
a recording without one keeps the stated speed with a warning, and the windows' order input
follows the estimate."""

import json
from dataclasses import replace

import numpy as np
import pytest

from datagen.geometry import bearing
from diagnosis.cli import main
from diagnosis.data import WindowDataset, read_metadata
from diagnosis.importers import Recording, write_recordings
from diagnosis.speeds import recording_speeds
from diagnosis.transfer import TransferConfig

FS = 12000.0


def shaft_machine(rng, rpm: float, seconds: float = 4.0) -> np.ndarray:
    """Unit Gaussian noise with the first 40 shaft harmonics of `rpm` (amplitude 0.3 each)."""
    t = np.arange(int(seconds * FS)) / FS
    k = np.arange(1, 41)[:, None]
    phases = rng.uniform(0, 2 * np.pi, (40, 1))
    return rng.standard_normal(t.size) + 0.3 * np.cos(2 * np.pi * k * rpm / 60 * t + phases).sum(0)


def two_recordings(path):
    """A file of a 6205: recording 1 with a shaft comb 1 % below its stated 1750 rpm, recording
    2 without one; 4 s each."""
    rng = np.random.default_rng(3)
    recordings = [
        Recording(shaft_machine(rng, 1733.0), FS, "healthy", 1750.0, 1),
        Recording(rng.standard_normal(int(4 * FS)), FS, "inner", 1750.0, 2),
    ]
    return write_recordings(path, recordings, bearing=bearing("6205"), source="t")


def test_each_recording_gets_its_own_speed_and_a_comb_less_one_keeps_the_stated(tmp_path):
    path = two_recordings(tmp_path / "real.h5")
    stated = read_metadata(path)
    lines = []
    meta = recording_speeds(path, stated, lines.append)
    rpm = meta.conditions["rpm"][0]
    ids = meta.conditions["recording"][0]
    assert rpm[ids == 1] == pytest.approx(1733.0, abs=60 * 0.1)  # a tenth of a hertz
    assert np.ptp(rpm[ids == 1]) == 0  # one speed for every sample of the recording
    assert np.all(rpm[ids == 2] == 1750.0)
    (text,) = lines
    assert "1 estimated" in text and "warning: 1 at the stated speed: 2 (no shaft comb)" in text
    assert np.all(stated.conditions["rpm"][0] == 1750.0)  # the file's metadata untouched
    # the order input reads the estimate: the 10th shaft harmonic at order 10, not 9.9
    order = {"name": "order", "max_order": 20.0, "n_bins": 401}
    window = int(FS)
    for speeds, expected in ((stated, 10.0 * 1733 / 1750), (meta, 10.0)):
        data = WindowDataset(path, window=window, representation=order, meta=speeds)
        spectrum = np.mean([data[i][0][0].numpy() for i in range(4)], axis=0)
        near = slice(190, 211)  # orders 9.5-10.5
        peak = 20.0 * (190 + np.argmax(spectrum[near])) / 400
        assert peak == pytest.approx(expected, abs=0.05)


def test_the_speed_option_is_checked_and_needs_a_stated_speed(tmp_path):
    with pytest.raises(ValueError, match="unknown speed 'measured'; allowed: stated, recording"):
        TransferConfig(speed="measured")
    rng = np.random.default_rng(0)
    recordings = [Recording(rng.standard_normal(int(2 * FS)), FS, "healthy", 1750.0, 1)]
    path = write_recordings(tmp_path / "real.h5", recordings, bearing=bearing("6205"), source="t")
    meta = read_metadata(path)
    speedless = replace(meta, conditions={"recording": meta.conditions["recording"]})
    with pytest.raises(ValueError, match=r"real\.h5: --speed recording needs the condition 'rpm'"):
        recording_speeds(path, speedless)


def test_the_envelope_command_reads_the_recordings_speeds(tmp_path, capsys):
    path = two_recordings(tmp_path / "real.h5")
    out = tmp_path / "run"
    assert main(["envelope", "--data", str(path), "--out", str(out), "--speed", "recording"]) == 0
    assert "real.h5: shaft speed per recording from its whole length: 1 estimated, -0.9" in (
        capsys.readouterr().err
    )
    assert json.loads((out / "metrics.json").read_text())["speed"] == "recording"
    assert main(["envelope", "--data", str(path), "--out", str(tmp_path / "stated")]) == 0
    assert "speed" not in json.loads((tmp_path / "stated" / "metrics.json").read_text())
