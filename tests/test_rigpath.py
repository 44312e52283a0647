"""The rig's transfer path from unlabelled recordings (datagen/rigpath.py) and its use by the
generator and `--match`."""

import numpy as np
import pytest
from scipy import signal as sps
from scipy.signal import find_peaks

from datagen import rigpath
from datagen.config import ConfigError, load_config
from datagen.generator import dataset_spec, generate_sample
from datagen.match import matched
from datagen.sensor import resonance_filter
from datagen.signals import kurtosis

FS = 12000.0
MODES = ((2500.0, 0.03, 3.0), (4200.0, 0.04, 2.0))


def synthetic_rig(n_samples=12, seed=0, lines=True, modes=MODES):
    """Recordings of a rig whose path has known resonances: white forcing and, with `lines`,
    strong shaft harmonics of 29.5 Hz, through a direct path plus `modes` (Hz, zeta, gain)."""
    rng = np.random.default_rng(seed)
    t = np.arange(int(FS)) / FS
    out = []
    for _ in range(n_samples):
        x = rng.standard_normal(t.size)
        if lines:
            x = x + np.sin(2 * np.pi * 29.5 * np.arange(1, 40)[:, None] * t).sum(axis=0)
        y = 0.1 * x
        for frequency, damping, gain in modes:
            b, a = resonance_filter(frequency, damping, FS)
            y = y + gain * sps.lfilter(b, a, x)
        out.append(y[None])
    return np.array(out)


def envelope_db(cepstrum, frequencies):
    return 10 / np.log(10) * rigpath.log_envelope(rigpath.lifted(cepstrum), FS, frequencies)


def test_a_synthetic_rig_s_resonances_come_back_from_its_recordings():
    cepstrum = rigpath.rig_cepstrum(synthetic_rig(), FS)
    assert cepstrum.size == round(rigpath.LIFTER_SECONDS * FS) + 1
    frequencies = np.arange(0.0, FS / 2, 5.0)
    envelope = envelope_db(cepstrum, frequencies)
    peaks, _ = find_peaks(envelope, prominence=3.0)
    found = frequencies[peaks]
    assert found.size == len(MODES)
    for (frequency, _, _), estimate in zip(MODES, found, strict=True):
        assert estimate == pytest.approx(frequency, rel=0.02)
    # the stronger mode stands higher, as its gain x quality factor says
    assert envelope[peaks[0]] > envelope[peaks[1]]


def test_the_machine_s_lines_do_not_move_the_envelope():
    frequencies = np.linspace(0.02 * FS, 0.45 * FS, 400)
    plain = rigpath.rig_cepstrum(synthetic_rig(lines=False), FS)
    with_lines = rigpath.rig_cepstrum(synthetic_rig(lines=True), FS)
    assert rigpath.envelope_error_db(with_lines, plain, FS) < 1.0
    assert np.abs(envelope_db(with_lines, frequencies) - envelope_db(plain, frequencies)).max() < 3


def test_the_minimum_phase_response_of_a_resonance_is_the_resonance_itself():
    # an all-pole resonance is minimum-phase: its magnitude alone gives back its response
    n = 4096
    poles = np.array([0.97 * np.exp(0.6j), 0.97 * np.exp(-0.6j), 0.5])
    a = np.real(np.poly(poles))
    _, response = sps.freqz([1.0, 0.3], a, worN=n // 2 + 1, include_nyquist=True)
    rebuilt = rigpath.minimum_phase(np.log(np.abs(response)), n)
    np.testing.assert_allclose(np.abs(rebuilt), np.abs(response), rtol=1e-6, atol=1e-9)
    impulse = np.fft.irfft(response, n)
    assert np.corrcoef(np.fft.irfft(rebuilt, n), impulse)[0, 1] > 0.999


def test_a_signal_through_the_rig_takes_the_rig_s_shape_and_keeps_its_impacts():
    rig = rigpath.rig_cepstrum(synthetic_rig(), FS)
    rng = np.random.default_rng(5)
    # a simulated signal of another shape: impacts at 105 Hz ringing a 900 Hz mode, and noise
    n = int(FS)
    impacts = np.zeros(n)
    impacts[:: int(FS / 105)] = 30.0
    b, a = resonance_filter(900.0, 0.05, FS)
    x = sps.lfilter(b, a, impacts + rng.standard_normal(n))[None]
    before = rigpath.envelope_error_db(rigpath.rig_cepstrum(x[None], FS), rig, FS)
    path = rigpath.drawn_path(rig, 0.0, 1.0, 0.0, 1.0)
    y = rigpath.through_rig(x, FS, path)
    after = rigpath.envelope_error_db(rigpath.rig_cepstrum(y[None], FS), rig, FS)
    assert before > 6.0 and after < 1.5
    assert np.sqrt(np.mean(y**2)) == pytest.approx(np.sqrt(np.mean(x**2)), rel=1e-9)
    kurtosis = np.mean(y**4) / np.mean(y**2) ** 2
    assert kurtosis > 6.0  # still impulsive
    # causal: every impact rings after it, so the envelope peaks follow the impact instants
    lead = np.argmax(np.abs(y[0, : int(FS / 105)]))
    assert lead < 0.2 * FS / 105


def test_the_drawn_path_moves_the_modes_and_scales_their_height():
    rig = rigpath.rig_cepstrum(synthetic_rig(), FS)
    frequencies = np.arange(0.0, FS / 2, 5.0)

    def peaks(warp, depth):
        envelope, factor, tilt = rigpath.drawn_path(rig, warp, depth, 0.0, 1.0)
        log = rigpath.path_log_magnitude(envelope, factor, tilt, FS, frequencies)
        found, properties = find_peaks(log, prominence=0.3)
        return frequencies[found], properties["prominences"]

    base, base_height = peaks(0.0, 1.0)
    moved, _ = peaks(0.05, 1.0)
    np.testing.assert_allclose(moved, 1.05 * base, rtol=0.01)
    _, deeper = peaks(0.0, 1.25)
    np.testing.assert_allclose(deeper, 1.25 * base_height, rtol=0.05)


def test_the_tilt_is_its_db_at_nyquist():
    rig = rigpath.rig_cepstrum(synthetic_rig(n_samples=3), FS)
    frequencies = np.array([0.0, FS / 2])
    flat = rigpath.path_log_magnitude(*rigpath.drawn_path(rig, 0, 1, 0.0, 1), FS, frequencies)
    tilted = rigpath.path_log_magnitude(*rigpath.drawn_path(rig, 0, 1, 3.0, 1), FS, frequencies)
    gain_db = 20 / np.log(10) * (tilted - flat)
    np.testing.assert_allclose(gain_db, [0.0, 3.0], atol=1e-9)


def test_recordings_weigh_the_same_whatever_their_number_of_samples():
    quiet = synthetic_rig(n_samples=2, seed=1, lines=False, modes=((1500.0, 0.03, 3.0),))
    loud = synthetic_rig(n_samples=10, seed=2, lines=False, modes=((4500.0, 0.03, 3.0),))
    signals = np.concatenate([quiet, loud])
    by_recording = rigpath.rig_cepstrum(signals, FS, np.array([0] * 2 + [1] * 10))
    frequencies = np.array([1500.0, 4500.0])
    heights = envelope_db(by_recording, frequencies)
    assert abs(heights[0] - heights[1]) < 2.0
    by_sample = envelope_db(rigpath.rig_cepstrum(signals, FS), frequencies)
    assert by_sample[1] - by_sample[0] > 4.0


def rig_config(overrides=(), **path):
    sections = load_config(
        "configs/generic.toml",
        overrides=[
            "simulation.fs=12000.0",
            "simulation.duration=0.5",
            "randomize.resonance_frequency=[1000.0, 4800.0]",
            # SNRs of a rig whose tones stand above its bearing's own lines
            "randomize.kurtosis_snr_db=[10.0, 40.0]",
            *overrides,
        ],
    )
    sections["rig"] = {
        "enabled": True,
        "path_cepstrum": [],
        "kurtosis": [],
        "line_share": [],
        **path,
    }
    return sections


def test_the_generator_passes_samples_through_the_rig_and_stores_its_draws():
    rig = rigpath.rig_cepstrum(synthetic_rig(n_samples=4), FS)
    plain = dataset_spec(rig_config())
    through = dataset_spec(rig_config(path_cepstrum=rig.tolist(), fs=FS))
    for index in range(3):
        a, b = generate_sample(plain, 0, index), generate_sample(through, 0, index)
        assert a.label == b.label and a.conditions["rpm"] == b.conditions["rpm"]
        assert np.isnan(a.conditions["path_warp"])
        for key in ("path_warp", "path_depth", "path_tilt_db", "path_order"):
            low, high = through.randomize[key]
            assert low <= b.conditions[key] <= high
        again = generate_sample(through, 0, index)
        np.testing.assert_array_equal(again.signal, b.signal)
    # the samples' long-term shape is the rig's
    signals = np.array([generate_sample(through, 0, i).signal for i in range(6)])
    assert rigpath.envelope_error_db(rigpath.rig_cepstrum(signals, FS), rig, FS) < 2.5


def test_noise_through_the_rig_s_path_is_white_before_it():
    rig = rigpath.rig_cepstrum(synthetic_rig(n_samples=4), FS).tolist()
    for path, colour_counts in (({}, True), ({"path_cepstrum": rig, "fs": FS}, False)):
        pink, white = (
            dataset_spec(rig_config([f"randomize.noise_colour=[{c}, {c}]"], **path))
            for c in (1.0, 0.0)
        )
        for index in range(2):
            a, b = generate_sample(pink, 0, index), generate_sample(white, 0, index)
            assert (not np.array_equal(a.signal, b.signal)) == colour_counts
            assert a.conditions["noise_colour"] == (1.0 if colour_counts else 0.0)


def test_a_disabled_rig_leaves_the_drawn_path_and_snr():
    rig = rigpath.rig_cepstrum(synthetic_rig(n_samples=2), FS).tolist()
    levels = list(np.linspace(4.0, 6.0, rigpath.RIG_QUANTILES.size))
    off = dataset_spec(rig_config(enabled=False, path_cepstrum=rig, fs=FS, kurtosis=levels))
    plain = dataset_spec(rig_config())
    assert off.rig is None
    np.testing.assert_array_equal(
        generate_sample(off, 0, 1).signal, generate_sample(plain, 0, 1).signal
    )


def test_a_path_at_another_rate_is_refused():
    rig = rigpath.rig_cepstrum(synthetic_rig(n_samples=2), FS)
    with pytest.raises(ConfigError, match="rig.fs must equal simulation.fs = 12000"):
        dataset_spec(rig_config(path_cepstrum=rig.tolist(), fs=48000.0))
    with pytest.raises(ConfigError, match="rig.path_cepstrum must be a list of at least 2"):
        dataset_spec(rig_config(path_cepstrum=[1.0], fs=FS))


def test_match_writes_the_rig_path_of_the_file():
    values = matched("data/cwru_excerpt.h5")
    assert values["rig.fs"] == values["simulation.fs"] == 12000.0
    cepstrum = np.array(values["rig.path_cepstrum"])
    assert cepstrum.size == round(rigpath.LIFTER_SECONDS * 12000.0) + 1
    assert np.all(np.isfinite(cepstrum))


def test_noise_at_the_snr_for_a_kurtosis_gives_that_kurtosis():
    rng = np.random.default_rng(7)
    n = 200_000
    impacts = np.zeros(n)
    impacts[::250] = rng.uniform(0.5, 1.5, impacts[::250].size)
    b, a = resonance_filter(2000.0, 0.05, FS)
    clean = sps.lfilter(b, a, impacts)
    clean_kurtosis = kurtosis(clean)
    assert clean_kurtosis > 15
    for target in (4.0, 8.0, 15.0):
        snr = rigpath.snr_for_kurtosis(clean_kurtosis, target, (-30.0, 60.0))
        noise = rng.standard_normal(n)
        noise *= np.sqrt(np.mean(clean**2) / 10 ** (snr / 10) / np.mean(noise**2))
        assert kurtosis(clean + noise) == pytest.approx(target, rel=0.05)
    # a signal no more impulsive than the target keeps the highest SNR; the bounds hold
    assert rigpath.snr_for_kurtosis(3.1, 8.0, (-5.0, 40.0)) == 40.0
    assert rigpath.snr_for_kurtosis(clean_kurtosis, 3.0001, (-5.0, 40.0)) == -5.0


def test_the_drawn_quantile_follows_the_rig_s_quantiles():
    windows = np.random.default_rng(3).gamma(2.0, 2.0, 4000) + 3.0
    signals = np.random.default_rng(4).standard_normal((40, 1, 2000))
    quantiles = rigpath.kurtosis_quantiles(signals, 500)
    assert quantiles.size == rigpath.RIG_QUANTILES.size
    assert np.all(np.diff(quantiles) >= 0) and 2.5 < quantiles[10] < 3.5  # Gaussian windows
    levels = np.quantile(windows, rigpath.RIG_QUANTILES)
    assert rigpath.drawn_quantile(levels, 0.5) == pytest.approx(np.median(windows))
    assert rigpath.drawn_quantile(levels, 0.0) == levels[0]


def test_the_generator_sets_each_sample_s_snr_from_the_rig_s_kurtosis():
    levels = list(np.linspace(4.0, 6.0, rigpath.RIG_QUANTILES.size))
    spec = dataset_spec(rig_config(kurtosis=levels))
    assert spec.rig.path is None
    for index in range(8):
        sample = generate_sample(spec, 0, index)
        target = sample.conditions["kurtosis_target"]
        assert 4.0 <= target <= 6.0
        if spec.classes[sample.label] != "healthy":
            low, high = spec.randomize["kurtosis_snr_db"]
            assert low <= sample.conditions["snr_db"] <= high
            reached = kurtosis(sample.signal).mean()
            if low < sample.conditions["snr_db"] < high:
                assert reached == pytest.approx(target, rel=0.25)


def test_the_envelope_on_its_grid_is_the_cosine_series():
    cepstrum = rigpath.lifted(rigpath.rig_cepstrum(synthetic_rig(n_samples=3), FS))
    frequencies = np.random.default_rng(0).uniform(0, FS, 500)
    n = np.arange(1, cepstrum.size)
    direct = cepstrum[0] + 2 * np.cos(2 * np.pi * np.outer(frequencies, n) / FS) @ cepstrum[1:]
    np.testing.assert_allclose(rigpath.log_envelope(cepstrum, FS, frequencies), direct, atol=2e-3)


def test_the_line_share_is_the_tones_share_of_the_power():
    rng = np.random.default_rng(5)
    n = int(FS)
    t = np.arange(n) / FS
    noise = rng.standard_normal((1, n))
    assert rigpath.line_share(noise, FS) < 0.01  # a Gaussian floor has no lines
    for amplitude in (0.3, 1.0, 3.0):
        phases = rng.uniform(0, 6, 4)
        frequencies = np.array([29.5, 59.0, 120.0, 1234.5])
        tones = amplitude * np.cos(2 * np.pi * np.outer(frequencies, t) + phases[:, None]).sum(0)
        tones = tones[None]
        expected = np.mean(tones**2) / np.mean((tones + noise) ** 2)
        assert rigpath.line_share(tones + noise, FS) == pytest.approx(expected, abs=0.03)


def test_the_tone_gain_brings_a_sample_to_the_drawn_line_share():
    rng = np.random.default_rng(6)
    n = int(FS)
    t = np.arange(n) / FS
    rest = rng.standard_normal((1, n)) + 0.5 * np.cos(2 * np.pi * 97.0 * t)[None]  # own line
    tones = sum(3.0 * k**-1.0 * np.cos(2 * np.pi * 29.5 * k * t) for k in range(1, 9))[None]
    drawn = rigpath.line_share(rest + tones, FS)
    assert drawn > 0.8
    for target in (0.2, 0.5, 0.8):
        gain = rigpath.tone_gain(tones, rest, FS, target)
        assert gain < 1
        assert rigpath.line_share(rest + gain * tones, FS) == pytest.approx(target, abs=0.03)
    # a share below the rest's own lines takes the tones to the lowest gain; one above the
    # sample's keeps them as drawn (never raised); no tones, no gain
    low, high = rigpath.TONE_GAIN_DB
    assert high == 0.0
    assert 20 * np.log10(rigpath.tone_gain(tones, rest, FS, 0.0)) == pytest.approx(low)
    assert rigpath.tone_gain(tones, rest, FS, 0.5 * (drawn + 1)) == 1.0
    assert rigpath.tone_gain(np.zeros_like(rest), rest, FS, 0.5) == 1.0


def test_the_generator_lowers_each_sample_s_tones_to_the_rig_s_line_share():
    shares = list(np.linspace(0.005, 0.01, rigpath.RIG_QUANTILES.size))  # a rig of weak lines
    rig = rigpath.rig_cepstrum(synthetic_rig(n_samples=4), FS).tolist()
    levels = list(np.linspace(4.0, 6.0, rigpath.RIG_QUANTILES.size))
    spec = dataset_spec(rig_config(path_cepstrum=rig, fs=FS, kurtosis=levels, line_share=shares))
    without = dataset_spec(rig_config(path_cepstrum=rig, fs=FS, kurtosis=levels))
    low, high = rigpath.TONE_GAIN_DB
    reached = 0
    for index in range(12):
        sample = generate_sample(spec, 0, index)
        plain = generate_sample(without, 0, index)
        target = sample.conditions["line_share_target"]
        assert 0.005 <= target <= 0.01
        assert np.isnan(plain.conditions["tone_gain_db"])
        # the same sample otherwise: the path and the kurtosis draws are those without it
        assert sample.conditions["path_warp"] == plain.conditions["path_warp"]
        assert sample.conditions["kurtosis_target"] == plain.conditions["kurtosis_target"]
        gain_db, share = sample.conditions["tone_gain_db"], rigpath.line_share(sample.signal, FS)
        assert low <= gain_db <= high
        if low < gain_db < high:  # lowered to the drawn share
            assert share == pytest.approx(target, abs=0.003)
            reached += 1
        elif gain_db == high:  # as drawn: fewer lines than the rig's already
            assert share <= target + 0.003
            np.testing.assert_allclose(sample.signal, plain.signal, rtol=1e-5, atol=1e-6)
        else:  # the bearing's own lines carry more than the drawn share
            assert share > target
        np.testing.assert_array_equal(generate_sample(spec, 0, index).signal, sample.signal)
    assert reached >= 4


def test_match_reads_the_rig_s_line_share_without_labels():
    values = matched("data/cwru_excerpt.h5")
    shares = np.array(values["rig.line_share"])
    assert shares.size == rigpath.RIG_QUANTILES.size
    assert np.all(np.diff(shares) >= 0) and 0 <= shares[0] and shares[-1] < 1
    # CWRU's recordings carry strong shaft and supply lines: a real share, not a floor's
    assert shares[10] > 0.1


def test_a_line_share_that_is_not_rising_shares_is_refused():
    bad = list(np.linspace(0.5, 0.1, rigpath.RIG_QUANTILES.size))
    with pytest.raises(ConfigError, match=r"rig.line_share must be 21 rising shares in \[0, 1\)"):
        dataset_spec(rig_config(line_share=bad))
    with pytest.raises(ConfigError, match="rig.line_share"):
        dataset_spec(rig_config(line_share=[0.1] * 20 + [1.0]))
