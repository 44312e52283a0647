"""Each fault type shows its own lines in the envelope spectrum, and only those."""

import pytest

from datagen.integrator import simulate
from datagen.signals import amplitude_at, envelope_spectrum, harmonic_amplitudes, line_prominence
from datagen.spec import OperatingPoint, SimulationSpec

from .conftest import FAULT_CASES

FS = 25600.0


def _envelope(er16k, defects, rpm=1750.0, duration=2.0):
    spec = SimulationSpec(er16k, OperatingPoint(rpm, 50.0), defects, duration=duration, fs=FS)
    run = simulate(spec)
    freqs, amps = envelope_spectrum(run.acceleration[1], FS)
    return run.frequencies, freqs, amps


@pytest.fixture(scope="module")
def spectra(er16k):
    return {name: _envelope(er16k, defects) for name, defects in FAULT_CASES.items()}


def _prominent(freqs, amps, frequency, factor=10.0):
    return line_prominence(freqs, amps, frequency) > factor


def test_outer_race_fault_rings_at_bpfo_and_harmonics(spectra):
    lines, freqs, amps = spectra["outer"]
    for k in (1, 2, 3):
        assert _prominent(freqs, amps, k * lines["bpfo"])
    bpfo = amplitude_at(freqs, amps, lines["bpfo"])
    assert bpfo > 20 * amplitude_at(freqs, amps, lines["bpfi"])
    assert bpfo > 20 * amplitude_at(freqs, amps, lines["ball"])


def test_inner_race_fault_rings_at_bpfi_with_shaft_sidebands(spectra):
    lines, freqs, amps = spectra["inner"]
    bpfi, shaft = lines["bpfi"], lines["shaft"]
    assert _prominent(freqs, amps, bpfi)
    assert _prominent(freqs, amps, bpfi - shaft)
    assert _prominent(freqs, amps, bpfi + shaft)
    # the defect turns through the load zone once per revolution: shaft-rate modulation
    assert _prominent(freqs, amps, shaft)
    assert amplitude_at(freqs, amps, bpfi) > 5 * amplitude_at(freqs, amps, lines["bpfo"])


def test_ball_fault_rings_at_twice_bsf_with_cage_sidebands(spectra):
    lines, freqs, amps = spectra["ball"]
    ball, cage = lines["ball"], lines["ftf"]
    assert _prominent(freqs, amps, ball)
    assert _prominent(freqs, amps, ball - cage)
    assert _prominent(freqs, amps, ball + cage)
    # the faulty ball travels with the cage through the load zone
    assert _prominent(freqs, amps, cage)
    assert amplitude_at(freqs, amps, ball) > 5 * amplitude_at(freqs, amps, lines["bpfo"])


def test_compound_fault_shows_both_lines_and_harmonics(spectra):
    lines, freqs, amps = spectra["compound"]
    # the neighbourhood is crowded with the other fault's lines: a lower but clear bar
    for k in (1, 2, 3):
        assert _prominent(freqs, amps, k * lines["bpfo"], 4.0)
        assert _prominent(freqs, amps, k * lines["ball"], 4.0)


def test_healthy_bearing_only_shows_the_ball_passage_line(spectra):
    lines, freqs, amps = spectra["healthy"]
    passage = harmonic_amplitudes(freqs, amps, lines["bpfo"])
    assert _prominent(freqs, amps, lines["bpfo"])  # varying compliance
    for name in ("bpfi", "ball", "shaft", "ftf"):
        assert amplitude_at(freqs, amps, lines[name]) < 0.01 * passage[0]
    _, outer_freqs, outer_amps = spectra["outer"]
    assert amplitude_at(outer_freqs, outer_amps, lines["bpfo"]) > 100 * passage[0]


@pytest.mark.parametrize("rpm", [1500.0, 1850.0])
def test_fault_lines_scale_with_speed(er16k, rpm):
    lines, freqs, amps = _envelope(er16k, FAULT_CASES["outer"], rpm=rpm, duration=1.0)
    assert lines["bpfo"] == pytest.approx(3.572 * rpm / 60, rel=1e-3)
    peak = freqs[(freqs > 0.8 * lines["bpfo"]) & (freqs < 1.2 * lines["bpfo"])]
    window = amps[(freqs > 0.8 * lines["bpfo"]) & (freqs < 1.2 * lines["bpfo"])]
    assert peak[window.argmax()] == pytest.approx(lines["bpfo"], abs=freqs[1])
