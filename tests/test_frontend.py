"""The diagnosis front end (datagen/frontend.py): pre-whitening removes tones and keeps
impulses, the kurtogram finds a resonance's band, the speed comes back from a simulated sample,
and the squared envelope spectrum puts a defect's rate at its order."""

import numpy as np
import pytest

from datagen.config import load_config
from datagen.frontend import (
    SHAFT_LINE_MIN,
    kurtogram_band,
    kurtogram_bands,
    prewhiten,
    recording_speed,
    refine_speed,
    ses_orders,
    spectral_kurtosis,
    squared_envelope_spectrum,
)
from datagen.generator import dataset_spec, generate_sample
from datagen.signals import amplitude_at, amplitude_spectrum

FS = 12000.0


def impulse_train(rate_hz, fs=FS, seconds=1.0, resonance=3000.0, damping=2000.0, seed=0):
    """Decaying resonance bursts at `rate_hz` in weak Gaussian noise, each interval jittered by
    1 % rms (the random slip of a real bearing, Randall & Antoni 2011: what makes its impacts
    cyclostationary rather than periodic, and so kept by pre-whitening)."""
    rng = np.random.default_rng(seed)
    n = int(fs * seconds)
    t = np.arange(n) / fs
    burst_t = np.arange(int(0.01 * fs)) / fs
    burst = np.exp(-damping * burst_t) * np.sin(2 * np.pi * resonance * burst_t)
    x = np.zeros(n + burst.size)
    starts = 0.005 + np.cumsum(rng.normal(1, 0.01, int(seconds * rate_hz) + 1) / rate_hz)
    for start in starts[starts < seconds]:
        i = int(start * fs)
        x[i : i + burst.size] += burst
    return x[:n] + 0.02 * rng.standard_normal(n), t


def test_prewhitening_removes_a_tone_and_keeps_an_impulse_train():
    pulses, t = impulse_train(107.0)
    tone = 20 * np.sin(2 * np.pi * 50.0 * t)  # a drive line 20x the bursts' peak
    whitened = prewhiten(pulses + tone)
    freqs, raw_spectrum = amplitude_spectrum(pulses + tone, FS)
    _, white_spectrum = amplitude_spectrum(whitened, FS)
    # the tone towers over the floor before, not after
    before = amplitude_at(freqs, raw_spectrum, 50.0) / np.median(raw_spectrum)
    after = amplitude_at(freqs, white_spectrum, 50.0) / np.median(white_spectrum)
    assert before > 100
    assert after < 3
    # the impulses stay impulsive (kurtosis well above a Gaussian's 3)
    kurtosis = np.mean((whitened - whitened.mean()) ** 4) / np.var(whitened) ** 2
    assert kurtosis > 10
    assert whitened.shape == pulses.shape


def test_spectral_kurtosis_is_zero_for_complex_gaussian_noise_and_large_for_impulses():
    rng = np.random.default_rng(1)
    noise = rng.standard_normal(20000) + 1j * rng.standard_normal(20000)
    assert abs(spectral_kurtosis(noise)) < 0.1
    sparse = np.zeros(20000, dtype=complex)
    sparse[::500] = 1
    assert spectral_kurtosis(sparse) > 100


def test_the_kurtogram_picks_the_band_of_a_synthetic_resonance():
    for resonance in (1500.0, 3500.0, 4800.0):
        pulses, _ = impulse_train(90.0, resonance=resonance, seed=2)
        noise = 0.3 * np.random.default_rng(3).standard_normal(pulses.size)
        low, high, kurtosis = kurtogram_band(pulses + noise, FS, min_width_hz=500.0)
        assert low <= resonance <= high
        assert high - low <= FS / 6 + 1  # a third of the spectrum or narrower
        assert kurtosis > 0.5


def test_the_kurtogram_tree_has_the_one_third_binary_levels():
    bands = kurtogram_bands(1200, min_width=1)
    widths = {
        level: {hi - lo for name, lo, hi in bands if name == level}
        for level in (0.0, 1.0, 1.6, 2.0, 2.6)
    }
    assert widths == {0.0: {1200}, 1.0: {600}, 1.6: {400}, 2.0: {300}, 2.6: {200}}
    assert all(hi - lo >= 250 for _, lo, hi in kurtogram_bands(1200, min_width=250))


def test_the_kurtogram_refuses_a_window_too_short_for_the_band():
    with pytest.raises(ValueError, match="no band"):
        kurtogram_band(np.random.default_rng(0).standard_normal(64), FS, min_width_hz=7000.0)


def simulated_sample(rpm, fault="outer", seed=0):
    overrides = [
        "simulation.duration=1.0",
        f"simulation.fs={FS}",
        "simulation.settle=0.1",
        "simulation.channels=['y']",
        f"randomize.rpm=[{rpm}, {rpm}]",
        "randomize.speed_fluctuation=[0, 0]",
        f"dataset.classes=['{fault}']",
        "randomize.resonance_frequency=[2000, 5000]",
        "background.enabled=true",
    ]
    spec = dataset_spec(load_config("configs/generic.toml", overrides), "--set")
    sample = generate_sample(spec, seed, 0)
    return sample.signal.astype(np.float64), sample.conditions


@pytest.mark.parametrize("offset", [-0.05, 0.0, 0.04])
def test_the_speed_comes_back_from_a_simulated_sample_within_half_a_percent(offset):
    signal, conditions = simulated_sample(1650.0)
    true_rpm = conditions["rpm"]
    estimate = refine_speed(signal, FS, true_rpm * (1 + offset))
    assert estimate.found
    assert abs(estimate.rpm / true_rpm - 1) < 0.005


def test_no_shaft_comb_in_gaussian_noise_gives_the_nominal_speed():
    rng = np.random.default_rng(4)
    estimates = [refine_speed(rng.standard_normal(4000), FS, 1750.0) for _ in range(50)]
    assert not any(estimate.found for estimate in estimates)
    assert {estimate.rpm for estimate in estimates} == {1750.0}
    assert max(estimate.score for estimate in estimates) < SHAFT_LINE_MIN


def lines(frequencies, amplitudes, seconds=4.0, seed=0):
    """Sinusoids at `frequencies` (Hz) with `amplitudes` in unit Gaussian noise at FS."""
    t = np.arange(int(FS * seconds)) / FS
    rng = np.random.default_rng(seed)
    pairs = zip(frequencies, amplitudes, strict=True)
    tones = sum(a * np.sin(2 * np.pi * f * t + rng.uniform(0, 6.3)) for f, a in pairs)
    return tones + rng.standard_normal(t.size)


def test_a_recording_s_speed_rejects_a_fault_family_that_mimics_a_shaft_comb():
    # a 6203's outer-race family at 1500 rpm (BPFO 3.053 x 25 Hz = 76.3 Hz, 20 harmonics),
    # with no shaft lines: every third harmonic of 25.44 Hz is one of its lines
    bpfo = 3.053
    fault = lines(bpfo * 25.0 * np.arange(1, 21), np.full(20, 0.5))
    assert refine_speed(fault, FS, 1500.0).found  # the plain comb takes the false speed
    estimate, reason = recording_speed(fault, FS, 1500.0, [bpfo, 4.947, 4.0])
    assert not estimate.found and estimate.rpm == 1500.0
    assert reason.startswith("3 x ") and "order 3.053" in reason
    # a shaft comb at 1488 rpm under the same family: its other harmonics carry it
    shaft = 1488.0 / 60
    both = fault + lines(shaft * np.arange(1, 41), np.full(40, 0.5), seed=1)
    estimate, reason = recording_speed(both, FS, 1500.0, [bpfo, 4.947, 4.0])
    assert reason is None and estimate.found
    assert estimate.rpm == pytest.approx(1488.0, abs=0.5)


def test_the_speed_search_refuses_what_cannot_hold_two_harmonics():
    with pytest.raises(ValueError, match="fewer than 2 revolutions"):
        refine_speed(np.ones(100), FS, 1750.0)
    with pytest.raises(ValueError, match="fraction"):
        refine_speed(np.ones(4000), FS, 1750.0, search=0.7)
    with pytest.raises(ValueError, match="> 0 rpm"):
        refine_speed(np.ones(4000), FS, 0.0)


def test_the_squared_envelope_spectrum_puts_an_impulse_rate_at_its_order():
    shaft_hz = 30.0
    pulses, _ = impulse_train(3.5848 * shaft_hz, resonance=3000.0, seed=5)
    tone = 5 * np.sin(2 * np.pi * 50.0 * np.arange(pulses.size) / FS)
    spectra, speed, bands = ses_orders(
        (pulses + tone)[None, :4000], FS, 60 * shaft_hz, speed_search=None
    )
    nearest = np.argmin(np.abs(np.linspace(0, 10, 201) - 3.5848))
    # in units of the spectrum's median; Gaussian noise alone peaks at 4.3 (50 windows)
    assert spectra[0, nearest - 1 : nearest + 2].max() > 8
    assert not speed.found and speed.rpm == 60 * shaft_hz
    low, high = bands[0]
    assert low <= 3000.0 <= high


def test_the_ses_input_checks_its_options_and_reads_the_front_end():
    from diagnosis.config import TrainConfig
    from diagnosis.representations import make_representation

    with pytest.raises(ValueError, match="demodulation must be one of"):
        make_representation({"name": "ses", "demodulation": "octave"})
    with pytest.raises(ValueError, match="set them with band"):
        TrainConfig(input="ses", input_options={"max_order": 20})
    config = TrainConfig(input="ses", input_options={"whiten": False}, order_bins=101)
    representation = make_representation(config.representation)
    assert (representation.whiten, representation.n_bins) == (False, 101)
    pulses, _ = impulse_train(3.5848 * 30.0, seed=6)
    features = representation(pulses[None, :4000], FS, 1800.0)
    assert features.shape == (1, 101) and features.dtype == np.float32
    nearest = np.argmin(np.abs(representation.order_axis() - 3.5848))
    assert features[0, nearest - 1 : nearest + 2].max() > np.log10(8)  # log10 of the floor units


def test_the_squared_envelope_in_mean_units_is_the_modulation_depth():
    """x = sqrt(1 + m cos(2 pi fm t)) cos(2 pi fc t): its squared envelope 1 + m cos reads m at
    fm in units of its mean (`units="mean"`), whatever the carrier's amplitude."""
    shaft_hz, order, depth = 25.0, 4.0, 0.6
    t = np.arange(int(FS)) / FS
    modulation = np.sqrt(1 + depth * np.cos(2 * np.pi * order * shaft_hz * t))
    for gain in (1.0, 30.0):
        x = gain * modulation * np.cos(2 * np.pi * 3000.0 * t)
        spectrum = squared_envelope_spectrum(x, FS, shaft_hz, (2000.0, 4000.0), 10.0, 201, "mean")
        at = np.linspace(0, 10, 201)
        assert spectrum[np.argmin(np.abs(at - order))] == pytest.approx(depth, rel=0.02)
        assert np.max(spectrum[np.abs(at - order) > 0.5]) < 0.02
    with pytest.raises(ValueError, match="units must be"):
        squared_envelope_spectrum(x, FS, shaft_hz, None, 10.0, 201, "rms")
