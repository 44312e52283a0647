"""The rig's own combs in `diagnosis envelope` (diagnosis/envelope.py, `--rig-lines drop`):
a comb every recording shows at an order no fault family explains is found without labels, the
fault lines on it are cleared, healthy windows stop being called faulty and a fault the comb
does not hide is still found; a fault's own harmonics and the shaft's are never taken for the
rig's."""

import json

import numpy as np
import pytest

from datagen.geometry import bearing
from datagen.io import write_dataset
from diagnosis.cli import main
from diagnosis.envelope import fault_lines, fault_orders, rig_combs, without_combs

FS = 12000.0
RPM = 1650.0
RIG_ORDER = 2.7
"""The synthetic rig's comb: its 2nd harmonic lies on BPFI (5.415), its 4th on 3xBPFO (10.755)
and its 6th on 3xBPFI + 1 of the 6205, where a healthy machine then shows 'fault' lines."""
ORDERS = fault_orders(bearing("6205"))


def line_orders(revolutions):
    lines, excluded = fault_lines(ORDERS, revolutions)
    return [line["order"] for group in lines.values() for line in group] + [
        line["order"] for line in excluded
    ]


def test_a_comb_with_sidebands_is_found_and_a_faults_or_the_shafts_harmonics_are_not():
    revolutions = 20.0
    comb = RIG_ORDER * np.arange(1, 7)
    sidebands = comb[:4] - 0.2
    found = rig_combs(np.sort(np.r_[comb, sidebands]), line_orders(revolutions), revolutions, 18.0)
    assert len(found) == 1
    assert found[0]["fundamental"] == pytest.approx(RIG_ORDER, abs=1e-9)
    assert found[0]["sidebands"] == [pytest.approx(0.2, abs=1e-9)]
    assert found[0]["harmonics"] == [1, 2, 3, 4, 5, 6] and found[0]["of"] == 6
    outer = ORDERS["bpfo"] * np.arange(1, 6)  # persistent where half the recordings are outer
    assert rig_combs(outer, line_orders(revolutions), revolutions, 18.0) == []
    shaft = np.arange(1.0, 9.0) + 0.01  # the shaft's comb, within half a cell
    assert rig_combs(shaft, line_orders(revolutions), revolutions, 18.0) == []
    sparse = RIG_ORDER * np.array([1, 2])  # fewer than three harmonics: not a comb
    assert rig_combs(sparse, line_orders(revolutions), revolutions, 18.0) == []


def test_lines_on_the_comb_are_cleared_and_a_family_wholly_on_it_is_kept_as_it_is():
    revolutions = 20.0
    lines, _ = fault_lines(ORDERS, revolutions)
    comb = [{"fundamental": RIG_ORDER, "sidebands": [], "harmonics": [1, 2], "of": 6}]
    kept, dropped, whole = without_combs(lines, comb, revolutions, 18.0)
    assert whole == []
    cells = {line["name"]: line["cells"] for group in kept.values() for line in group}
    before = {line["name"]: line["cells"] for group in lines.values() for line in group}
    assert cells["1xBPFI"] < 0.5 * before["1xBPFI"]  # 5.4 +/- 2 cells cut from 5.415's
    assert cells["1xBPFO"] == before["1xBPFO"]  # 3.585: clear of 2.7 and 5.4
    guard = 2.0 / revolutions
    for group in kept.values():
        for line in group:
            for low, high in line["segments"]:
                k = np.arange(1, 8) * RIG_ORDER
                assert np.all((high <= k - guard + 1e-12) | (low >= k + guard - 1e-12))
    # at 10 revolutions a comb at BPFO / 2 covers every outer line: the family cannot be told
    # from it
    lines, _ = fault_lines(ORDERS, 10.0)
    half = [{"fundamental": ORDERS["bpfo"] / 2, "sidebands": [], "harmonics": [1, 2], "of": 8}]
    kept, dropped, whole = without_combs(lines, half, 10.0, 18.0)
    assert whole == ["outer"] and kept["outer"] == lines["outer"]
    assert not any(name.endswith("BPFO") for name in dropped)


def modulated(rng, combs, seconds=1.0):
    """Gaussian noise amplitude-modulated by each (orders, depth) of `combs`, orders of the
    shaft (RPM): lines there in its squared envelope spectrum."""
    t = np.arange(round(seconds * FS)) / FS
    signal = rng.standard_normal(t.size)
    for orders, depth in combs:
        tones = [np.cos(2 * np.pi * order * RPM / 60 * t) for order in orders]
        signal *= 1 + depth * np.mean(tones, axis=0)
    return signal


def rig_file(path, healthy=6, outer=6, samples=5):
    """Recordings of `samples` one-second samples, every one with the rig's comb, the last
    `outer` with an outer-race fault's (BPFO and its harmonics)."""
    rng = np.random.default_rng(0)
    rig = (RIG_ORDER * np.arange(1, 7), 1.2)
    fault = (ORDERS["bpfo"] * np.arange(1, 4), 0.6)
    signals, labels, recordings = [], [], []
    for recording in range(healthy + outer):
        faulty = recording >= healthy
        for _ in range(samples):
            signals.append(modulated(rng, [rig, fault] if faulty else [rig])[None])
            labels.append(int(faulty))
            recordings.append(recording)
    n = len(signals)
    return write_dataset(
        path,
        np.array(signals),
        fs=FS,
        labels=np.array(labels),
        label_names=["healthy", "outer"],
        channels=["y"],
        conditions={"rpm": (np.full(n, RPM), "rpm"), "recording": (np.array(recordings), "")},
        config_toml="",
        bearing=bearing("6205"),
    )


def test_the_rigs_comb_stops_false_alarms_and_leaves_the_fault_found(tmp_path, capsys):
    path = rig_file(tmp_path / "rig.h5")
    reports = {}
    for choice in ("keep", "drop"):
        out = tmp_path / choice
        args = ["envelope", "--data", str(path), "--out", str(out), "--rig-lines", choice]
        assert main([*args, "--false-alarm", "0.05"]) == 0
        reports[choice] = json.loads((out / "metrics.json").read_text())
    err = capsys.readouterr().err
    keep, drop = (reports[choice]["report"]["per_class"] for choice in ("keep", "drop"))
    assert keep["healthy"]["recall"] < 0.5  # the comb on BPFI and 3xBPFO: false alarms
    assert drop["healthy"]["recall"] >= 0.9  # 30 windows at 5 %: 1.5 alarms expected
    assert drop["outer"]["recall"] >= 0.9
    combs = reports["drop"]["rig_lines"]["combs"]
    assert [round(comb["fundamental"], 2) for comb in combs] == [RIG_ORDER]
    assert reports["keep"]["rig_lines"] is None
    assert f"{path}: the rig's own comb at 2.7 orders" in err
