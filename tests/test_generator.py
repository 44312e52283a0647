"""The randomized generator: labels and conditions as configured, the fault lines of every
class, the SNR of the added noise, the nominal mode and the validation of its config."""

import contextlib
import io
import math
import re

import numpy as np
import pytest

from datagen.cli import main
from datagen.conditions import CONDITION_UNITS
from datagen.config import load_config
from datagen.contact import combined_contact_constant
from datagen.dataset import write_range
from datagen.defects import clock_to_angle
from datagen.faults import DEFECT_KINDS, class_defects
from datagen.generator import dataset_spec, generate_sample
from datagen.geometry import characteristic_frequencies
from datagen.io import read_dataset
from datagen.sensor import transmission_path
from datagen.signals import amplitude_at, envelope_spectrum

SMALL = ["simulation.duration=0.25", "simulation.fs=12000", "simulation.settle=0.1"]
"""Short samples: 0.25 s at 12 kHz after 0.1 s of settling."""


def toml_list(values) -> str:
    """A Python list of names or numbers as a TOML value for --set."""
    return "[" + ", ".join(f'"{v}"' if isinstance(v, str) else repr(v) for v in values) + "]"


def small_spec(*overrides):
    return dataset_spec(load_config(None, [*SMALL, *overrides]), "--set")


def set_options(overrides) -> list[str]:
    return [arg for override in overrides for arg in ("--set", override)]


def run(argv) -> tuple[int, str]:
    """main(argv) in-process; returns the exit status and stdout."""
    stdout = io.StringIO()
    with contextlib.redirect_stdout(stdout):
        status = main(argv)
    return status, stdout.getvalue()


# --- labels and conditions ------------------------------------------------------------------

CLASSES = ["healthy", "outer", "inner+outer", "ball", "inner"]
WEIGHTS = [1, 1, 1, 0, 1]  # no ball samples: the class is still listed, with count 0
RANGES = {
    "rpm": [1200, 1400],
    "load": [60, 90],
    "speed_fluctuation": [0.001, 0.002],
    "speed_fluctuation_frequency": [1, 2],
    "outer_width": [0.5e-3, 0.9e-3],
    "outer_depth": [0.1e-3, 0.2e-3],
    "inner_width": [0.3e-3, 0.6e-3],
    "inner_depth": [0.1e-3, 0.15e-3],
    "ball_diameter": [0.4e-3, 0.8e-3],
    "ball_depth": [0.1e-3, 0.2e-3],
    "ball_strike_probability": [0.5, 0.9],
    "clearance": [3e-6, 6e-6],
    "slip": [0.005, 0.01],
    "resonances": [0, 2],
    "resonance_frequency": [2000, 4000],
    "resonance_damping": [0.03, 0.06],
    "resonance_gain": [1, 2],
    "unbalance_fraction": [0.05, 0.1],
    "misalignment_fraction": [0.02, 0.04],
    "snr_db": [5, 15],
    "noise_colour": [0.2, 0.4],
    "sensor_gain": [0.9, 1.1],
}
CLOCK_SPREAD, TOLERANCE = 0.5, 0.05
# Stored condition -> the [randomize] range it is drawn from.
DRAWN = {
    "load_n": "load",
    "n_resonances": "resonances",
    "n_background_resonances": "resonances",
    **{name: name for name in RANGES if name in CONDITION_UNITS},
    **{
        f"{prefix}resonance_{quantity}_{k}": f"resonance_{quantity}"
        for quantity in ("frequency", "damping", "gain")
        for k in range(1, RANGES["resonances"][1] + 1)
        for prefix in ("", "background_")
    },
}
LABELLED = [
    f"dataset.classes={toml_list(CLASSES)}",
    f"dataset.class_weights={toml_list(WEIGHTS)}",
    f"randomize.outer_clock_spread={CLOCK_SPREAD}",
    f"randomize.system_tolerance={TOLERANCE}",
    *(f"randomize.{key}={toml_list(value)}" for key, value in RANGES.items()),
    "background.enabled=true",
]


@pytest.fixture(scope="module")
def labelled(tmp_path_factory):
    """16 samples written by `datagen generate`: (path, dataset, spec)."""
    path = tmp_path_factory.mktemp("labelled") / "data.h5"
    options = [*SMALL, *LABELLED, "dataset.batch=8"]
    argv = ["generate", "--out", str(path), "--samples", "16", "--seed", "5", "--workers", "1"]
    status, _ = run(argv + set_options(options))
    assert status == 0
    return path, read_dataset(path), small_spec(*LABELLED)


def test_label_names_are_the_configured_classes_in_order(labelled):
    _, data, _ = labelled
    assert data.label_names == CLASSES
    counts = np.bincount(data.labels, minlength=len(CLASSES))
    assert counts[CLASSES.index("ball")] == 0  # weight 0
    assert all(counts[i] > 0 for i, weight in enumerate(WEIGHTS) if weight)


def test_every_condition_is_stored_with_its_units(labelled):
    _, data, _ = labelled
    assert {name: units for name, (_, units) in data.conditions.items()} == CONDITION_UNITS


def test_defect_quantities_are_nan_exactly_where_the_class_lacks_the_defect(labelled):
    _, data, _ = labelled
    for row, label in enumerate(data.labels):
        kinds = class_defects(data.label_names[label])
        n_resonances = {
            path: int(data.conditions[f"n_{path}resonances"][0][row])
            for path in ("", "background_")
        }
        for name, (values, _) in data.conditions.items():
            kind = name.split("_")[0]
            if re.fullmatch(r"(outer|inner)_(width|depth|gap)_\d", name):  # a further pit
                pits = data.conditions[f"{kind}_pits"][0][row]
                applies = kind in kinds and int(name[-1]) <= pits
            elif kind in DEFECT_KINDS:
                applies = kind in kinds
            elif name.startswith(("resonance_", "background_resonance_")):
                path = "background_" if name.startswith("background_") else ""
                applies = int(name.rsplit("_", 1)[1]) <= n_resonances[path]
            elif name == "compound_size_ratio":
                applies = len(kinds) > 1
            elif name.startswith(("baseline_", "path_", "kurtosis_", "line_share_", "tone_gain")):
                applies = False  # no healthy baseline, no rig here
            else:
                applies = True
            assert np.isfinite(values[row]) == applies, (name, data.label_names[label])


def test_a_compound_sizes_its_spall_from_its_pit_within_the_ranges():
    """compound = ball + outer: outer width = pit diameter x compound_size_ratio, kept inside
    randomize.outer_width; a single outer fault keeps its own draw."""
    spec = dataset_spec(
        load_config(
            None,
            [
                "dataset.classes=['compound', 'outer']",
                "randomize.compound_size_ratio=[0.5, 1.25]",
                "randomize.outer_width=[0.2e-3, 1.0e-3]",
                "randomize.ball_diameter=[0.1e-3, 1.5e-3]",
                "simulation.duration=0.04",  # 2 impacts of the outer race at 1500 rpm
                "simulation.settle=0.01",
            ],
        )
    )
    kept = clipped = 0
    for index in range(24):
        sample = generate_sample(spec, 0, index, noise=False)
        c = sample.conditions
        width, ratio = c["outer_width"], c["compound_size_ratio"]
        assert 0.2e-3 <= width <= 1.0e-3
        if spec.classes[sample.label] == "outer":
            assert np.isnan(ratio)
            continue
        assert 0.5 <= ratio <= 1.25
        expected = c["ball_diameter"] * ratio
        assert width == pytest.approx(np.clip(expected, 0.2e-3, 1.0e-3), rel=1e-12)
        kept += 0.2e-3 < expected < 1.0e-3
        clipped += not 0.2e-3 < expected < 1.0e-3
    assert kept and clipped  # both cases exercised


def _finite(data, name):
    values = data.conditions[name][0]
    return values[np.isfinite(values)]


def test_drawn_values_lie_in_their_configured_ranges(labelled):
    _, data, spec = labelled
    for name, key in DRAWN.items():
        low, high = RANGES[key]
        values = _finite(data, name)
        assert np.all((values >= low) & (values <= high)), name
        assert values.size or name.startswith("ball_"), name  # no ball defects: weight 0
    assert np.all(_finite(data, "n_resonances") % 1 == 0)
    load = data.conditions["load_n"][0]
    for force in ("unbalance", "misalignment"):
        fraction = data.conditions[f"{force}_n"][0] / load
        low, high = RANGES[f"{force}_fraction"]
        assert np.all((fraction >= low) & (fraction <= high)), force
    angles = ("inner_angle_deg", "ball_angle_deg", "cage_angle_deg", "unbalance_phase_deg")
    for name in (*angles, "misalignment_phase_deg", "speed_fluctuation_phase_deg"):
        assert np.all((_finite(data, name) >= 0) & (_finite(data, name) < 360)), name
    bottom = math.degrees(clock_to_angle(6.0)) % 360  # 270: outer spalls at 6 o'clock +/- spread
    spread = 30 * CLOCK_SPREAD  # 30 degrees per clock hour
    assert np.all(np.abs(_finite(data, "outer_angle_deg") - bottom) <= spread)
    nominal = {
        "hertz_constant": combined_contact_constant(spec.nominal.geometry),
        **{
            name: getattr(spec.nominal.system, name)
            for name in (
                "shaft_mass",
                "pedestal_mass",
                "pedestal_stiffness",
                "shaft_damping",
                "pedestal_damping",
            )
        },
    }
    for name, value in nominal.items():
        scale = data.conditions[name][0] / value
        assert np.all(np.abs(scale - 1) <= TOLERANCE), name
        assert np.ptp(scale) > 0, name  # drawn, not nominal


def test_inspect_prints_the_counts_per_class(labelled):
    path, data, _ = labelled
    status, stdout = run(["inspect", str(path)])
    assert status == 0
    counts = {
        name: int(count)
        for _, name, count in re.findall(r"^\s+(\d+) (\S+)\s+(\d+)$", stdout, re.MULTILINE)
    }
    expected = np.bincount(data.labels, minlength=len(CLASSES))
    assert counts == dict(zip(CLASSES, expected.tolist(), strict=True))
    assert "16 samples x 2 channels (x, y) x 3000 points at 12000 Hz" in stdout


# --- fault lines ------------------------------------------------------------------------------

FAULT_CLASSES = ["healthy", "outer", "inner", "ball", "inner+outer", "compound"]
LINE = {"outer": "bpfo", "inner": "bpfi", "ball": "ball"}  # ball: 2 x BSF, the pit's impact rate
RESONANCE, BAND = 3000.0, (2000.0, 4500.0)
# One housing resonance at 3 kHz, strong race and ball defects (the outer spall small, so that
# its impacts do not bury those of a second defect), every pit revolution striking. The noise
# is scaled to each sample's own power, so at high SNR a healthy sample's faint ball-passage
# content in the resonance band would rise above its floor: 3 dB keeps it buried while the
# impacts of a defect stand far out.
FAULTY = [
    "simulation.duration=1.0",
    f"dataset.classes={toml_list(FAULT_CLASSES)}",
    "randomize.snr_db=[3, 3]",
    "randomize.resonances=[1, 1]",
    f"randomize.resonance_frequency=[{RESONANCE}, {RESONANCE}]",
    "randomize.resonance_damping=[0.05, 0.05]",
    "randomize.resonance_gain=[2, 2]",
    "randomize.outer_width=[0.3e-3, 0.4e-3]",
    "randomize.outer_depth=[0.05e-3, 0.1e-3]",
    "randomize.inner_width=[1.2e-3, 1.4e-3]",
    "randomize.inner_depth=[0.2e-3, 0.3e-3]",
    "randomize.ball_diameter=[1.2e-3, 1.4e-3]",
    "randomize.ball_depth=[0.2e-3, 0.3e-3]",
    "randomize.ball_strike_probability=[1, 1]",
]
ORDERS = np.arange(0.5, 12.0, 0.01)  # multiples of the shaft speed


@pytest.fixture(scope="module")
def order_spectra(tmp_path_factory):
    """Class name -> mean envelope spectrum (vertical channel, resonance band) over the
    class's samples, on the ORDERS grid, from 48 one-second samples."""
    spec = small_spec(*FAULTY)
    path = write_range(spec, tmp_path_factory.mktemp("faults") / "data.h5", 3, 0, 48, workers=2)
    data = read_dataset(path)
    vertical = data.channels.index("y")
    rpm = data.conditions["rpm"][0]
    spectra = {name: [] for name in data.label_names}
    for signal, label, speed in zip(data.signals, data.labels, rpm, strict=True):
        freqs, amplitudes = envelope_spectrum(signal[vertical], data.fs, BAND)
        shaft_hz = speed / 60
        spectra[data.label_names[label]].append(np.interp(ORDERS, freqs / shaft_hz, amplitudes))
    assert all(len(rows) >= 4 for rows in spectra.values()), {k: len(v) for k, v in spectra.items()}
    return {name: np.mean(rows, axis=0) for name, rows in spectra.items()}, spec


def prominence(spectrum, order):
    """Peak within 0.05 orders of `order` over the median of its neighbourhood (0.1 to 0.4
    orders away): 1 for a flat floor."""
    distance = np.abs(ORDERS - order)
    line = amplitude_at(ORDERS, spectrum, order, tolerance=0.05)
    return line / np.median(spectrum[(distance > 0.1) & (distance < 0.4)])


def test_fault_lines_stand_out_in_the_envelope_spectra(order_spectra):
    spectra, spec = order_spectra
    orders = characteristic_frequencies(spec.nominal.geometry, 1.0)  # per unit shaft speed
    for name, spectrum in spectra.items():
        found = {kind: prominence(spectrum, orders[line]) for kind, line in LINE.items()}
        for kind in class_defects(name):
            assert found[kind] > 4, (name, found)
        if name == "healthy":
            assert max(found.values()) < 3, found
    # A race fault does not show the other race's line.
    assert prominence(spectra["outer"], orders["bpfi"]) < 3
    assert prominence(spectra["inner"], orders["bpfo"]) < 3


def test_an_inner_race_fault_is_modulated_at_the_shaft_rate(order_spectra):
    # The spall turns with the shaft through the load zone, whose load distribution scales its
    # impacts once per revolution: sidebands at BPFI +- 1x in the drawn samples (random spall
    # position, load, clearance, slip), near the BPFI line's own height. The stationary
    # outer-race spall meets every ball at one load; only the drawn unbalance modulates it.
    spectra, spec = order_spectra
    orders = characteristic_frequencies(spec.nominal.geometry, 1.0)
    inner, outer = spectra["inner"], spectra["outer"]
    for side in (-1, 1):
        # measured: inner 20.3 and 17.4 (BPFI: 21.1); outer 4.1 and 3.0 (BPFO: 37.2)
        assert prominence(inner, orders["bpfi"] + side) > 0.5 * prominence(inner, orders["bpfi"])
        assert prominence(outer, orders["bpfo"] + side) < 0.25 * prominence(outer, orders["bpfo"])


# --- transmission path and noise --------------------------------------------------------------


def test_the_resonance_filter_is_the_prewarped_bilinear_transform_of_its_analog_form():
    from scipy import signal as sps

    from datagen.sensor import resonance_filter

    for frequency, damping, fs in ((3000.0, 0.03, 12000.0), (20000.0, 0.08, 64000.0)):
        omega = 2 * np.pi * frequency
        warped = np.pi * frequency / np.tan(np.pi * frequency / fs)
        expected = sps.bilinear([omega, 0.0], [1.0, 2 * damping * omega, omega**2], fs=warped)
        for mine, theirs in zip(resonance_filter(frequency, damping, fs), expected, strict=True):
            np.testing.assert_allclose(mine, theirs, rtol=1e-12, atol=1e-15)
        _, response = sps.freqz(*resonance_filter(frequency, damping, fs), [frequency], fs=fs)
        np.testing.assert_allclose(abs(response[0]), 1 / (2 * damping), rtol=1e-9)  # peak Q


def test_transmission_path_passes_a_steady_input_without_ringing():
    # A record is a window of a running machine: the housing must not ring at its start as if
    # struck by a step (the resonances are band-passes, so a steady input passes unchanged).
    steady = np.full((2, 2000), 3.0)
    out = transmission_path(steady, 12000.0, [1500.0, 4000.0], [0.02, 0.05], [3.0, 1.0])
    np.testing.assert_allclose(out, steady, rtol=1e-9)


def test_noise_has_the_drawn_snr_per_channel():
    spec = small_spec("dataset.samples=6")
    for index in range(6):
        noisy = generate_sample(spec, 11, index)
        clean = generate_sample(spec, 11, index, noise=False)
        assert noisy.label == clean.label
        np.testing.assert_equal(noisy.conditions, clean.conditions)
        noise = noisy.signal.astype(float) - clean.signal
        snr = 10 * np.log10(
            np.mean(clean.signal.astype(float) ** 2, axis=-1) / np.mean(noise**2, axis=-1)
        )
        assert snr.shape == (2,)
        np.testing.assert_allclose(snr, noisy.conditions["snr_db"], atol=0.5)


def test_a_pit_strikes_with_the_share_of_its_full_drop():
    # share 0: the pit never meets the races, so the signal is the healthy bearing's; a
    # larger share, a larger departure from it (the same draws otherwise: a constant share
    # takes nothing from the random stream).
    common = [
        "randomize.ball_strike_probability=[1, 1]",
        "randomize.ball_diameter=[0.3e-3, 0.3e-3]",
        "randomize.resonances=[0, 0]",
    ]
    signals = {}
    for share in (0.0, 0.5, 1.0):
        spec = small_spec(
            *common, 'dataset.classes=["ball"]', f"randomize.ball_strike_share=[{share}, {share}]"
        )
        signals[share] = generate_sample(spec, 4, 0, noise=False).signal.astype(float)
    healthy = generate_sample(small_spec(*common, 'dataset.classes=["healthy"]'), 4, 0, noise=False)
    np.testing.assert_allclose(signals[0.0], healthy.signal, rtol=1e-6, atol=1e-9)
    departure = {s: np.sqrt(np.mean((x - healthy.signal) ** 2)) for s, x in signals.items()}
    assert departure[1.0] > 1.5 * departure[0.5] > 0, departure


def test_a_race_defect_strikes_with_the_share_of_its_full_drop():
    # randomize.race_strike_share: share 0, the healthy bearing's signal; on a spall shallower
    # than the ball's contact deflection, a larger share a larger departure from it; the
    # default [1, 1] takes nothing from the random stream, a range only after every other draw
    common = [
        "randomize.outer_width=[0.25e-3, 0.25e-3]",  # H_max 1.6 um
        "randomize.resonances=[0, 0]",
    ]
    signals = {}
    for share in ("[0, 0]", "[0.5, 0.5]", "[1, 1]", "[0.5, 1.0]"):
        spec = small_spec(
            *common, 'dataset.classes=["outer"]', f"randomize.race_strike_share={share}"
        )
        signals[share] = generate_sample(spec, 4, 0, noise=False)
    healthy = generate_sample(small_spec(*common, 'dataset.classes=["healthy"]'), 4, 0, noise=False)
    np.testing.assert_allclose(signals["[0, 0]"].signal, healthy.signal, rtol=1e-6, atol=1e-9)
    departure = {
        s: np.sqrt(np.mean((x.signal.astype(float) - healthy.signal) ** 2))
        for s, x in signals.items()
    }
    assert departure["[1, 1]"] > 1.5 * departure["[0.5, 0.5]"] > 0, departure
    default = generate_sample(small_spec(*common, 'dataset.classes=["outer"]'), 4, 0, noise=False)
    np.testing.assert_array_equal(default.signal, signals["[1, 1]"].signal)
    np.testing.assert_equal(default.conditions, signals["[0.5, 1.0]"].conditions)
    assert not np.array_equal(default.signal, signals["[0.5, 1.0]"].signal)


def test_a_race_damage_of_several_pits_is_drawn_stored_and_simulated():
    """randomize.KIND_pits draws the number of pits per race, the further ones within the
    race's width and depth ranges and randomize.pit_gap after the one before, from a stream of
    their own: every other draw, and every sample without such a race, stays the same."""
    classes = 'dataset.classes=["inner", "outer", "ball"]'
    pits = ["randomize.outer_pits=[1, 3]", "randomize.inner_pits=[3, 3]"]
    pits += ["randomize.pit_gap=[0.2e-3, 0.6e-3]", "randomize.outer_width=[0.5e-3, 1.0e-3]"]
    one, several = small_spec(classes, pits[-1]), small_spec(classes, *pits)
    counts = []
    for index in range(8):
        plain, damaged = (generate_sample(spec, 3, index) for spec in (one, several))
        kind = one.classes[plain.label]
        c = damaged.conditions
        assert damaged.label == plain.label
        changed = {name for name in c if not _same(c[name], plain.conditions[name])}
        assert all(re.fullmatch(rf"{kind}_(pits|(width|depth|gap)_\d)", n) for n in changed)
        if kind == "ball":  # no race damage: the very same sample
            np.testing.assert_array_equal(damaged.signal, plain.signal)
            continue
        count = int(c[f"{kind}_pits"])
        counts.append((kind, count))
        for k in range(2, 4):
            for quantity, (low, high) in (
                ("width", several.randomize[f"{kind}_width"]),
                ("depth", several.randomize[f"{kind}_depth"]),
                ("gap", (0.2e-3, 0.6e-3)),
            ):
                value = c[f"{kind}_{quantity}_{k}"]
                assert (low <= value <= high) if k <= count else math.isnan(value)
        same = np.array_equal(damaged.signal, plain.signal)
        assert same == (count == 1), (kind, count)
    assert {count for kind, count in counts if kind == "inner"} == {3}
    assert len({count for kind, count in counts if kind == "outer"}) > 1


def test_a_drawn_unbalance_force_grows_with_the_square_of_the_speed():
    """randomize.unbalance_mass_radius: an unbalance m e (kg m) whose centrifugal force
    m e omega^2 adds to the fraction of the load; the rest of the sample is unchanged."""
    ranges = ["randomize.unbalance_fraction=[0.1, 0.1]", "randomize.rpm=[600, 3600]"]
    plain = small_spec('dataset.classes=["outer"]', *ranges)
    spec = small_spec(
        'dataset.classes=["outer"]', *ranges, "randomize.unbalance_mass_radius=[2e-4, 2e-4]"
    )
    for index in range(4):
        before, after = generate_sample(plain, 0, index), generate_sample(spec, 0, index)
        c = after.conditions
        omega = 2 * math.pi * c["rpm"] / 60
        assert c["unbalance_mass_radius"] == 2e-4
        assert c["unbalance_n"] == pytest.approx(0.1 * c["load_n"] + 2e-4 * omega**2, rel=1e-12)
        assert before.conditions["unbalance_mass_radius"] == 0.0
        assert before.conditions["unbalance_n"] == pytest.approx(0.1 * c["load_n"], rel=1e-12)
        others = set(c) - {"unbalance_n", "unbalance_mass_radius"}
        assert all(_same(c[name], before.conditions[name]) for name in others)


def _same(a: float, b: float) -> bool:
    return a == b or (math.isnan(a) and math.isnan(b))


# --- nominal mode -----------------------------------------------------------------------------


def test_nominal_mode_uses_the_configured_values():
    nominal = [
        "dataset.randomize=false",
        'dataset.classes=["outer"]',
        "operating.unbalance=5",
        "operating.misalignment=2",
        "defects.outer.width=0.8e-3",
    ]
    sample = generate_sample(small_spec(*nominal), 0, 0)
    conditions = sample.conditions
    assert conditions["rpm"] == 1750 and conditions["load_n"] == 50
    assert conditions["unbalance_n"] == 5 and conditions["misalignment_n"] == 2
    assert conditions["outer_width"] == 0.8e-3 and conditions["outer_angle_deg"] == 270
    assert math.isnan(conditions["snr_db"]) and math.isnan(conditions["slip"])
    # Every nominal value acts on the signal: forces, the outer-race profile.
    for change in ("operating.unbalance=0", "defects.outer.profile=smoothed"):
        other = generate_sample(small_spec(*nominal, change), 0, 0)
        assert not np.array_equal(other.signal, sample.signal), change


# --- config validation through the CLI ------------------------------------------------------


def test_a_bad_set_is_named_as_the_set_even_when_another_option_replaces_it(tmp_path, capsys):
    # a later --samples must not hide a bad --set dataset.samples, and the error names the
    # --set, not the config file
    out = tmp_path / "out.h5"
    argv = ["generate", "--config", "configs/default.toml", "--out", str(out), "--samples", "4"]
    status = main([*argv, "--set", "dataset.samples=many"])
    stderr = capsys.readouterr().err
    assert status == 2 and stderr.count("\n") == 1, stderr
    assert "--set dataset.samples=many: dataset.samples must be of type int" in stderr
    assert "default.toml" not in stderr and not out.exists()


@pytest.mark.parametrize(
    "override, fragments",
    [
        ("randomize.rmp=[1, 2]", ["randomize.rmp", "allowed", "rpm"]),
        ('randomize.rpm="fast"', ["randomize.rpm", "list", "fast"]),
        ("dataset.samples=1.5", ["dataset.samples", "int"]),
        ("randomize.rpm=[]", ["randomize.rpm", "[low, high]"]),
        ("randomize.load=[150, 20]", ["randomize.load", "inverted"]),
        ("randomize.outer_width=[1e-4, 8e-3]", ["randomize.outer_width", "ball diameter"]),
        ("randomize.ball_diameter=[1e-4, 8e-3]", ["randomize.ball_diameter", "ball diameter"]),
        ('dataset.classes=["healthy", "cracked"]', ["cracked", "allowed", "inner+outer"]),
        ('dataset.classes=[["inner"]]', ["dataset.classes", "names"]),
        ('dataset.class_weights=["a", 1, 1, 1, 1]', ["dataset.class_weights", "numbers"]),
        ("dataset.class_weights=[1, 1]", ["dataset.class_weights", "5"]),
        ("dataset.seed=-1", ["dataset.seed", "[0, 2**64 - 1]"]),
        ("randomize.profile=round", ["randomize.profile", "rectangular", "smoothed"]),
        ("randomize.speed_fluctuation_frequency=[0, 0]", ["speed_fluctuation_frequency", "> 0"]),
        ("randomize.resonance_frequency=[1000, 7000]", ["resonance_frequency", "6000"]),
        ("background.shaft_harmonics=[0, 3]", ["background.shaft_harmonics", ">= 1"]),
        ("background.mesh_sidebands=[0, 2]", ["background.mesh_sidebands", "[0, 1]"]),
        ("background.motor_slip=[0, 1]", ["background.motor_slip", "[0, 1)"]),
        ('background.components=["shaft", "hum"]', ["background.components", "impulses"]),
        ("background.ratio_db=[10, 0]", ["background.ratio_db", "inverted"]),
        ("randomize.ball_strike_share=[0.5, 1.5]", ["randomize.ball_strike_share", "[0, 1]"]),
        ("randomize.ball_strike_races=random", ["randomize.ball_strike_races", "independent"]),
        ("randomize.race_strike_share=[0, 1.5]", ["randomize.race_strike_share", "[0, 1]"]),
        ("randomize.outer_pits=[1, 4]", ["randomize.outer_pits", "[1, 3]"]),
        ("randomize.inner_pits=[1.5, 2]", ["randomize.inner_pits", "integers"]),
        ("randomize.pit_gap=[0, 0.01]", ["randomize.pit_gap", "ball diameter"]),
        ("randomize.unbalance=[0, 0.1]", ["randomize.unbalance ", "randomize.unbalance_fraction"]),
        ("randomize.misalignment=[0, 0.1]", ["randomize.misalignment_fraction"]),
    ],
)
def test_config_errors_exit_2_and_write_nothing(tmp_path, capsys, override, fragments):
    out = tmp_path / "data.h5"
    argv = ["generate", "--out", str(out), "--workers", "1"]
    status = main(argv + set_options([*SMALL, "dataset.samples=2", override]))
    stderr = capsys.readouterr().err
    assert status == 2
    assert stderr.startswith("datagen: error: ") and stderr.count("\n") == 1, stderr
    for fragment in fragments:
        assert fragment in stderr, stderr
    assert list(tmp_path.iterdir()) == []  # neither the file nor a partial file


def test_nominal_defects_are_checked_against_the_bearing(tmp_path, capsys):
    overrides = ["dataset.randomize=false", "defects.outer.width=0.01"]
    status = main(["generate", "--out", str(tmp_path / "d.h5"), *set_options(overrides)])
    assert status == 2
    assert "defects.outer" in capsys.readouterr().err
    assert list(tmp_path.iterdir()) == []
