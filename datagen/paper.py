"""Regenerate the reference paper's verification figures and a comparison table.

Figures 10 (ball fault) and 12 (compound fault): time signal, zoom with the measured impulse
spacings, envelope autocorrelation, acceleration amplitude spectrum and envelope spectrum.
Figures 14-16: amplitudes of fBPFO, fBPB and their 2x, 3x harmonics in the acceleration amplitude
spectrum (what the paper plots) vs radial load, defect size and shaft speed, for the ball,
outer-race and compound faults, with the measured line frequencies against theory.
`paper_comparison.md` puts our numbers beside the paper's.

The signal is the vertical pedestal acceleration (channel y), m/s^2. Entry point: `generate`.
"""

from __future__ import annotations

import copy
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from matplotlib.figure import Figure
from scipy import signal as sps

from .config import build_spec, load_config
from .integrator import Simulation, simulate
from .io import atomic_output
from .resources import bundled_config
from .signals import amplitude_at, amplitude_spectrum, envelope, envelope_spectrum

DEFAULT_CONFIG = bundled_config("paper_er16k")
VERTICAL = 1  # row of Simulation.acceleration: pedestal y
N_HARMONICS = 3
LINE_NAMES = {"bpfo": "fBPFO", "ball": "fBPB"}
LINE_COLOURS = {"bpfo": "tab:red", "ball": "tab:blue"}
STUDY_FAULTS = ("ball", "outer", "compound")
FAULT_LINES = {"ball": ("ball",), "outer": ("bpfo",), "compound": ("bpfo", "ball")}
"""The lines each fault excites (a ball pit gives fBPB, an outer-race spall fBPFO)."""
FAULT_TITLES = {"ball": "ball fault", "outer": "outer-race fault", "compound": "compound fault"}
# Above the ~1 kHz shaft-contact resonance the impacts are short bursts; below it the
# resonances ring for several ms and blur the spacing between impacts.
ENVELOPE_BAND = (2000.0, 10000.0)
BALL_WINDOW = (1.40, 1.44)  # s, paper Fig. 10(b)
COMPOUND_WINDOW = (1.56, 1.66)  # s, paper Fig. 12(b)
SPACING_COLOURS = ("tab:green", "tab:purple")
HARMONIC_STYLES = {2: "s--", 3: "^:"}
SPACING_LAGS = (2e-3, 15e-3)  # s, searched for impulse spacings: 1/fBPB, 1/fBPFO ~ 7-10 ms
SPACING_MAX_FREQUENCY = 2000.0  # Hz, envelope content used for the autocorrelation
SPECTRUM_LIMIT = 500.0  # Hz shown in the spectra: 3 x fBPB = 406 Hz at 1750 rpm
DPI = 100


@dataclass(frozen=True)
class Study:
    """One parameter study of the paper's section 5: config entries set to each value."""

    figure: int
    filename: str
    label: str
    entries: tuple[str, ...]  # 'section.key' config entries that take the study value
    values: tuple[float, ...]  # config units
    scale: float = 1.0  # displayed unit per config unit


STUDIES = {
    "load": Study(
        14,
        "fig14_load.png",
        "radial load (N)",
        ("operating.load",),
        (10.0, 30.0, 50.0, 100.0, 150.0),
    ),
    "size": Study(
        15,
        "fig15_defect_size.png",
        "defect size (mm): outer-race width = ball pit diameter",
        ("defects.outer.width", "defects.ball.diameter"),
        (0.6e-3, 0.9e-3, 1.2e-3, 1.5e-3),
        scale=1e3,
    ),
    "speed": Study(
        16,
        "fig16_speed.png",
        "shaft speed (rpm)",
        ("operating.rpm",),
        (1550.0, 1650.0, 1750.0, 1850.0),
    ),
}


BALL_FIGURE = "fig10_ball_fault.png"
COMPOUND_FIGURE = "fig12_compound_fault.png"
COMPARISON_FILE = "paper_comparison.md"
OUTPUT_FILES = (
    BALL_FIGURE,
    COMPOUND_FIGURE,
    *(study.filename for study in STUDIES.values()),
    COMPARISON_FILE,
)
"""The files `generate` writes into its directory."""


@dataclass(frozen=True)
class LineResult:
    """One characteristic line across a study's values (acceleration amplitude spectrum)."""

    theory: np.ndarray  # Hz, kinematic frequency at each value
    peak: np.ndarray  # Hz, measured (interpolated) peak frequency of the fundamental
    amplitudes: np.ndarray  # m/s^2, [n_values, N_HARMONICS]: 1x, 2x, 3x
    resolution: float  # Hz, frequency bin of the spectra


@dataclass(frozen=True)
class StudyResult:
    study: Study
    values: tuple[float, ...]
    lines: dict[str, dict[str, LineResult]]  # fault -> line name -> result


def _varied(sections: dict, entries: tuple[str, ...], value: float) -> dict:
    varied = copy.deepcopy(sections)
    for entry in entries:
        section, key = entry.rsplit(".", 1)
        varied[section][key] = value
    return varied


def simulate_fault(sections: dict, fault: str) -> Simulation:
    """Simulate `fault` (one of faults.FAULTS) with the resolved config `sections`."""
    return simulate(build_spec(sections, fault))


def peak_frequency(freqs: np.ndarray, amplitudes: np.ndarray, near: float) -> float:
    """Frequency (Hz) of the spectral line near `near` Hz: the largest bin within 2 % of it (at
    least 2 bins), refined by a parabola through the log amplitudes of that bin and its
    neighbours (the Hann main lobe is close to a Gaussian, so the error is a small fraction of a
    bin)."""
    resolution = freqs[1] - freqs[0]
    candidates = np.flatnonzero(np.abs(freqs - near) <= max(0.02 * near, 2 * resolution))
    i = candidates[np.argmax(amplitudes[candidates])]
    left, centre, right = np.log(amplitudes[i - 1 : i + 2])
    return float(freqs[i] + 0.5 * (left - right) / (left - 2 * centre + right) * resolution)


def _strongest_lag(autocorrelation: np.ndarray, fs: float, lags: tuple[float, float]) -> float:
    """Lag (s) of the most prominent autocorrelation peak between `lags`, refined by a
    parabola through it and its neighbours."""
    lo, hi = round(lags[0] * fs), round(lags[1] * fs)
    segment = autocorrelation[lo:hi]
    peaks, props = sps.find_peaks(segment, prominence=0)
    i = peaks[np.argmax(props["prominences"])]
    left, centre, right = segment[i - 1 : i + 2]
    return (lo + i + 0.5 * (left - right) / (left - 2 * centre + right)) / fs


def _spacing_stages(
    x: np.ndarray, fs: float, count: int, lags: tuple[float, float], max_frequency: float
) -> list[tuple[float, np.ndarray]]:
    """(period in s, normalised envelope autocorrelation it was read from) for each of the
    `count` impulse trains; see impulse_spacings."""
    env = envelope(x, fs, ENVELOPE_BAND)
    env = env - env.mean()
    # Zero-padded to twice the length, so the inverse FFT of the power is the linear
    # autocorrelation; the content above max_frequency would only sharpen its peaks.
    freqs = np.fft.rfftfreq(2 * env.size, 1 / fs)
    power = np.abs(np.fft.rfft(env, 2 * env.size)) ** 2
    power[freqs > max_frequency] = 0.0
    notch = 4 * (freqs[1] - freqs[0])  # +/- 2 bins of the unpadded spectrum
    stages = []
    for _ in range(count):
        autocorrelation = np.fft.irfft(power)[: env.size]
        autocorrelation /= autocorrelation[0]
        period = _strongest_lag(autocorrelation, fs, lags)
        stages.append((period, autocorrelation))
        for k in range(1, int(max_frequency * period) + 1):
            power[np.abs(freqs - k / period) <= notch] = 0.0
    return stages


def impulse_spacings(
    x: np.ndarray,
    fs: float,
    count: int = 1,
    lags: tuple[float, float] = SPACING_LAGS,
    max_frequency: float = SPACING_MAX_FREQUENCY,
) -> list[float]:
    """The `count` dominant impulse repetition periods (s) of `x`, strongest first, measured
    from the autocorrelation of its envelope (2-10 kHz band): the most prominent
    autocorrelation peak between `lags` (s) gives a period; the comb of lines at its multiples
    is then removed from the envelope spectrum, so that a weaker train shows (the ball impacts
    under the outer-race ones of a compound fault)."""
    return [period for period, _ in _spacing_stages(x, fs, count, lags, max_frequency)]


def _line_results(sims: list[Simulation], lines: tuple[str, ...]) -> dict[str, LineResult]:
    spectra = [amplitude_spectrum(sim.acceleration[VERTICAL], sim.fs) for sim in sims]
    results = {}
    for line in lines:
        theory = np.array([sim.frequencies[line] for sim in sims])
        peak = np.array(
            [peak_frequency(f, a, f0) for (f, a), f0 in zip(spectra, theory, strict=True)]
        )
        amplitudes = np.array(
            [
                [amplitude_at(f, a, k * f0) for k in range(1, N_HARMONICS + 1)]
                for (f, a), f0 in zip(spectra, theory, strict=True)
            ]
        )
        results[line] = LineResult(theory, peak, amplitudes, float(spectra[0][0][1]))
    return results


def parameter_study(
    sections: dict,
    study: str,
    faults: tuple[str, ...] = STUDY_FAULTS,
    values: tuple[float, ...] | None = None,
) -> StudyResult:
    """Run one of STUDIES ('load', 'size', 'speed') for `faults`, each value set on top of the
    resolved config `sections` (the paper's other conditions when that is the paper config);
    `values` defaults to the study's. Returns the line frequencies and amplitudes."""
    spec = STUDIES[study]
    values = spec.values if values is None else tuple(values)
    lines = {}
    for fault in faults:
        sims = [simulate_fault(_varied(sections, spec.entries, value), fault) for value in values]
        lines[fault] = _line_results(sims, FAULT_LINES[fault])
    return StudyResult(spec, values, lines)


def is_increasing(values: np.ndarray) -> bool:
    return bool(np.all(np.diff(values) > 0))


# ---------------------------------------------------------------------------------------------
# Figures


def _write_atomic(path: Path, write: Callable[[Path], None]) -> Path:
    """Write `path` through io.atomic_output: a reader never sees a half-written file."""
    with atomic_output(path) as temporary:
        write(temporary)
    return path


def _save(figure: Figure, path: Path) -> Path:
    return _write_atomic(path, lambda temporary: figure.savefig(temporary, format="png", dpi=DPI))


def _mark_lines(ax, frequencies: dict, freqs: np.ndarray, amplitudes: np.ndarray):
    """Dashed markers at 1x..3x fBPFO and fBPB, with the amplitude read there."""
    top = ax.get_ylim()[1]
    for line, colour in LINE_COLOURS.items():
        for k in range(1, N_HARMONICS + 1):
            f = k * frequencies[line]
            if f > SPECTRUM_LIMIT:
                continue
            ax.axvline(f, color=colour, ls="--", lw=0.8, alpha=0.7)
            ax.plot(f, amplitude_at(freqs, amplitudes, f), "o", color=colour, ms=4)
            label = ("" if k == 1 else f"{k}") + LINE_NAMES[line]
            ax.text(f, top, label, color=colour, rotation=90, va="top", ha="right", fontsize=8)


def _zoom_window(window: tuple[float, float], duration: float) -> tuple[float, float]:
    """The paper's zoom window, moved to the end of a record shorter than it."""
    width = window[1] - window[0]
    start = max(0.0, min(window[0], duration - width))
    return start, start + width


def _annotate_spacings(ax, t: np.ndarray, env: np.ndarray, spacings: list[float], top: float):
    """Mark the envelope's impact peaks and, for each measured spacing, the first pair of
    peaks that far apart (the paper's A1-A2 / B1-B2)."""
    fs = 1 / (t[1] - t[0])
    peaks, _ = sps.find_peaks(env, height=0.25 * env.max(), distance=max(1, round(1e-3 * fs)))
    ax.plot(t[peaks], env[peaks], "v", color="k", ms=4, label="impact peaks (envelope)")
    times = t[peaks]
    for level, (spacing, colour) in enumerate(zip(spacings, SPACING_COLOURS, strict=False)):
        gaps = times[None, :] - times[:, None]
        pairs = np.argwhere(np.abs(gaps - spacing) < 0.03 * spacing)
        if not len(pairs):
            continue
        first, second = times[pairs[0]]
        height = top * (0.78 - 0.14 * level)
        ax.annotate(
            "", (second, height), (first, height), arrowprops={"arrowstyle": "<->", "color": colour}
        )
        ax.text(
            (first + second) / 2,
            height + 0.02 * top,
            f"{spacing * 1e3:.2f} ms",
            color=colour,
            ha="center",
            va="bottom",
            fontsize=9,
        )


def _signal_figure(
    sim: Simulation,
    title: str,
    window: tuple[float, float],
    stages: list[tuple[float, np.ndarray]],
    path: Path,
) -> Path:
    spacings = [period for period, _ in stages]
    y = sim.acceleration[VERTICAL]
    t = sim.time
    figure = Figure(figsize=(11, 11), layout="constrained")
    grid = figure.add_gridspec(4, 3)
    figure.suptitle(title)

    ax = figure.add_subplot(grid[0, :])
    ax.plot(t, y, lw=0.3, color="tab:gray")
    ax.axvspan(*window, color="tab:orange", alpha=0.3)
    ax.set(xlabel="time (s)", ylabel="acceleration y (m/s²)", title="(a) time signal")

    ax = figure.add_subplot(grid[1, :2])
    inside = (t >= window[0]) & (t <= window[1])
    env = envelope(y, sim.fs, ENVELOPE_BAND)
    ax.plot(t[inside], y[inside], lw=0.5, color="tab:gray", label="acceleration")
    ax.plot(t[inside], env[inside], lw=0.7, color="tab:orange", label="envelope, 2-10 kHz band")
    top = 1.4 * np.abs(y[inside]).max()  # headroom for the spacing arrows
    ax.set_ylim(-top, top)
    _annotate_spacings(ax, t[inside], env[inside], spacings, top)
    ax.set(xlabel="time (s)", ylabel="m/s²", title=f"(b) zoom {window[0]:.2f}-{window[1]:.2f} s")
    ax.legend(loc="lower right", fontsize=8)

    ax = figure.add_subplot(grid[1, 2])
    lags = np.arange(round(0.03 * sim.fs)) / sim.fs
    for stage, ((spacing, autocorrelation), colour) in enumerate(
        zip(stages, SPACING_COLOURS, strict=False)
    ):
        residual = "" if stage == 0 else f", {spacings[0] * 1e3:.2f} ms comb removed"
        ax.plot(lags * 1e3, autocorrelation[: lags.size], lw=0.8, color=colour, alpha=0.8)
        ax.axvline(spacing * 1e3, color=colour, ls="--", label=f"{spacing * 1e3:.2f} ms{residual}")
    expected = ", ".join(
        f"1/{LINE_NAMES[line]} = {1e3 / sim.frequencies[line]:.2f} ms" for line in LINE_NAMES
    )
    ax.set(xlabel="lag (ms)", title=f"(c) envelope autocorrelation\n({expected})")
    ax.title.set_fontsize(9)
    ax.legend(fontsize=8)

    spectra = (
        ("(d) acceleration amplitude spectrum", amplitude_spectrum(y, sim.fs)),
        (
            "(e) envelope spectrum (2-10 kHz band)",
            envelope_spectrum(y, sim.fs, ENVELOPE_BAND),
        ),
    )
    for row, (name, (freqs, amplitudes)) in enumerate(spectra, start=2):
        ax = figure.add_subplot(grid[row, :])
        shown = freqs <= SPECTRUM_LIMIT
        ax.plot(freqs[shown], amplitudes[shown], lw=0.7, color="k")
        ax.set_ylim(0, 1.15 * amplitudes[shown & (freqs > 5.0)].max())
        ax.set_xlim(0, SPECTRUM_LIMIT)
        _mark_lines(ax, sim.frequencies, freqs, amplitudes)
        ax.set(xlabel="frequency (Hz)", ylabel="amplitude (m/s²)", title=name)
    return _save(figure, path)


def _conditions(sections: dict, study: Study) -> str:
    """The fixed conditions of a study, for its title."""
    parts = []
    if "operating.rpm" not in study.entries:
        parts.append(f"{sections['operating']['rpm']:g} rpm")
    if "operating.load" not in study.entries:
        parts.append(f"{sections['operating']['load']:g} N")
    if "defects.ball.diameter" not in study.entries:
        outer = sections["defects.outer"]["width"] * 1e3
        ball = sections["defects.ball"]["diameter"] * 1e3
        parts.append(f"outer-race width {outer:g} mm, ball pit {ball:g} mm")
    return ", ".join(parts)


def _study_figure(result: StudyResult, sections: dict, path: Path) -> Path:
    study = result.study
    x = np.array(result.values) * study.scale
    faults = list(result.lines)
    figure = Figure(figsize=(13, 9.5), layout="constrained")
    axes = figure.subplots(3, len(faults), squeeze=False)
    figure.suptitle(
        f"Fig. {study.figure} (regenerated): acceleration-spectrum line amplitudes vs "
        f"{study.label.split(' (')[0]}\n({_conditions(sections, study)}; vertical pedestal "
        f"acceleration)"
    )
    for column, fault in enumerate(faults):
        top, middle, bottom = axes[:, column]
        for line, lr in result.lines[fault].items():
            colour = LINE_COLOURS[line]
            name = LINE_NAMES[line]
            top.plot(x, lr.amplitudes[:, 0], "o-", color=colour, label=name)
            for k in range(2, N_HARMONICS + 1):
                style = HARMONIC_STYLES[k]
                middle.plot(x, lr.amplitudes[:, k - 1], style, color=colour, label=f"{k}{name}")
            bottom.plot(x, lr.peak - lr.theory, "o-", color=colour, label=f"{name} peak - theory")
        resolution = next(iter(result.lines[fault].values())).resolution
        bottom.axhspan(-resolution, resolution, color="tab:green", alpha=0.15, label="±1 bin")
        top.set(title=f"{FAULT_TITLES[fault]}: fundamentals", ylabel="amplitude (m/s²)")
        middle.set(title="2x and 3x harmonics", ylabel="amplitude (m/s²)")
        for ax in (top, middle):
            ax.set_ylim(bottom=0)
        bottom.set(
            title="measured peak frequency - theory",
            ylabel="Hz",
            xlabel=study.label.split(":")[0],
            ylim=(-2 * resolution, 2 * resolution),
        )
        for ax in (top, middle, bottom):
            ax.legend(fontsize=8)
            ax.grid(alpha=0.3)
    return _save(figure, path)


# ---------------------------------------------------------------------------------------------
# Comparison table


def _table(header: list[str], rows: list[list[str]]) -> list[str]:
    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    lines += ["| " + " | ".join(row) + " |" for row in rows]
    return lines + [""]


def _yes_no(values: np.ndarray) -> str:
    return "yes" if is_increasing(values) else "**no**"


def _amplitude(value: float) -> str:
    return f"{value:.3g}"


def _frequency_section(sims: dict[str, Simulation]) -> list[str]:
    rows = []
    paper = {  # (fault, line): theory, paper simulation, paper experiment, Hz
        ("compound", "bpfo"): ("104.19", "104.4", "104.7"),
        ("ball", "ball"): ("135.5", "135.5", "136.5"),
        ("compound", "ball"): ("135.5", "135.5", "139.6"),
    }
    for (fault, line), (theory, simulated, measured) in paper.items():
        sim = sims[fault]
        y = sim.acceleration[VERTICAL]
        f0 = sim.frequencies[line]
        acceleration = peak_frequency(*amplitude_spectrum(y, sim.fs), f0)
        enveloped = peak_frequency(*envelope_spectrum(y, sim.fs, ENVELOPE_BAND), f0)
        rows.append(
            [
                f"{LINE_NAMES[line]}, {FAULT_TITLES[fault]}",
                theory,
                simulated,
                measured,
                f"{f0:.2f}",
                f"{acceleration:.2f}",
                f"{enveloped:.2f}",
            ]
        )
    resolution = sims["ball"].fs / sims["ball"].acceleration.shape[1]
    return [
        "## Characteristic frequencies (Hz)",
        "",
        f"Our peaks: largest bin near the line, refined by a parabola through the log amplitudes "
        f"(bin {resolution:g} Hz).",
        "",
        *_table(
            [
                "line",
                "paper: theory",
                "paper: simulation",
                "paper: experiment",
                "ours: theory",
                "ours: acceleration-spectrum peak",
                "ours: envelope-spectrum peak",
            ],
            rows,
        ),
    ]


def _spacing_section(
    sims: dict[str, Simulation], spacings: dict[str, list[float]], window: tuple[float, float]
) -> list[str]:
    rows = []
    paper = {"bpfo": "9.3 (as printed; 1/104.19 Hz = 9.60)", "ball": "7.38"}
    for fault, measured in spacings.items():
        for spacing in measured:
            # Name each measured train after the nearer kinematic period.
            line = min(LINE_NAMES, key=lambda n: abs(spacing * sims[fault].frequencies[n] - 1))
            theory = 1 / sims[fault].frequencies[line]
            rows.append(
                [
                    f"{FAULT_TITLES[fault]}, 1/{LINE_NAMES[line]}",
                    f"{theory * 1e3:.2f}",
                    paper[line],
                    f"{spacing * 1e3:.3f}",
                    f"{(spacing / theory - 1) * 100:+.2f} %",
                ]
            )
    sim = sims["ball"]
    t = sim.time
    inside = (t >= window[0]) & (t <= window[1])
    env = envelope(sim.acceleration[VERTICAL], sim.fs, ENVELOPE_BAND)[inside]
    peaks, _ = sps.find_peaks(env, height=0.25 * env.max(), distance=round(1e-3 * sim.fs))
    return [
        "## Impulse spacings (ms)",
        "",
        "Ours: strongest peak of the envelope autocorrelation (2-10 kHz band) between 2 and 15 ms; "
        "for the compound fault the first train's comb of lines is then removed from the envelope "
        "spectrum and the next strongest peak taken.",
        "",
        *_table(["spacing", "theory", "paper", "ours (measured)", "ours vs theory"], rows),
        f"Impulses in the ball-fault zoom {window[0]:.2f}-{window[1]:.2f} s: paper 5 (Fig. 10b); "
        f"ours {len(peaks)} (envelope peaks above 25 % of the window's largest). In our model the "
        "pit strikes only while its ball is in the load zone, so the impacts come in bursts at the "
        "cage rate rather than as a steady train.",
        "",
    ]


def _compound_section(sims: dict[str, Simulation]) -> list[str]:
    spectra = {
        "acceleration": amplitude_spectrum,
        "envelope": lambda y, fs: envelope_spectrum(y, fs, ENVELOPE_BAND),
    }
    rows = []
    for name, spectrum in spectra.items():
        computed = {
            fault: spectrum(sims[fault].acceleration[VERTICAL], sims[fault].fs)
            for fault in ("ball", "outer", "compound")
        }
        for line in LINE_NAMES:
            for k in range(1, N_HARMONICS + 1):
                f = k * sims["compound"].frequencies[line]
                amp = {fault: amplitude_at(*fa, f) for fault, fa in computed.items()}
                rows.append(
                    [
                        name,
                        ("" if k == 1 else f"{k}") + LINE_NAMES[line],
                        *(_amplitude(amp[fault]) for fault in ("ball", "outer", "compound")),
                        f"{amp['compound'] / amp['ball']:.2f}",
                        f"{amp['compound'] / amp['outer']:.2f}",
                    ]
                )
    return [
        "## Compound vs single fault: line amplitudes (m/s²)",
        "",
        "Paper (Figs. 10c, 12c): the compound fault's line amplitudes are larger than the single "
        "ball fault's. Ours: the ratio columns (> 1: larger with the compound fault).",
        "",
        *_table(
            [
                "spectrum",
                "line",
                "ball only",
                "outer only",
                "compound",
                "compound / ball",
                "compound / outer",
            ],
            rows,
        ),
    ]


def _study_section(result: StudyResult, sections: dict) -> list[str]:
    study = result.study
    header = [
        "fault",
        "line",
        *(f"{v * study.scale:g}" for v in result.values),
        "grows monotonically",
    ]
    rows = []
    for fault, lines in result.lines.items():
        for line, lr in lines.items():
            for k in range(1, N_HARMONICS + 1):
                amplitudes = lr.amplitudes[:, k - 1]
                label = ("" if k == 1 else f"{k}") + LINE_NAMES[line]
                rows.append(
                    [
                        FAULT_TITLES[fault],
                        label if k > 1 else f"**{label}**",
                        *map(_amplitude, amplitudes),
                        _yes_no(amplitudes),
                    ]
                )
            deviation = np.abs(lr.peak - lr.theory).max()
            rows.append(
                [
                    FAULT_TITLES[fault],
                    f"{LINE_NAMES[line]} peak (theory), Hz",
                    *(f"{p:.2f} ({f:.2f})" for p, f in zip(lr.peak, lr.theory, strict=True)),
                    f"max deviation {deviation:.3f} Hz (bin {lr.resolution:g} Hz)",
                ]
            )
    return [
        f"### Fig. {study.figure}: {study.label}",
        "",
        f"Fixed: {_conditions(sections, study)}. Amplitudes in m/s², acceleration spectrum.",
        "",
        *_table(header, rows),
    ]


def _study_summary(results: list[StudyResult]) -> list[str]:
    """One line per study: which lines do not grow monotonically."""
    lines = []
    for result in results:
        failing = [
            f"{('' if k == 0 else f'{k + 1}') + LINE_NAMES[line]} ({FAULT_TITLES[fault]})"
            for fault, by_line in result.lines.items()
            for line, lr in by_line.items()
            for k in range(N_HARMONICS)
            if not is_increasing(lr.amplitudes[:, k])
        ]
        fundamentals = all(
            is_increasing(lr.amplitudes[:, 0])
            for by_line in result.lines.values()
            for lr in by_line.values()
        )
        lines.append(
            f"- {result.study.label.split(':')[0]}: fundamentals grow monotonically in all modes: "
            f"{'yes' if fundamentals else '**no**'}; not monotonic: "
            f"{', '.join(failing) if failing else 'none'}."
        )
    return lines


def _markdown(
    config_path: Path,
    sections: dict,
    sims: dict[str, Simulation],
    spacings: dict[str, list[float]],
    window: tuple[float, float],
    results: list[StudyResult],
) -> str:
    simulation = sections["simulation"]
    lines = [
        "# Reference paper vs bearingsim: verification numbers",
        "",
        "Regenerate: `datagen paper --out docs/figures --overwrite` (equivalently "
        '`python -c "from pathlib import Path; from datagen.paper import generate; '
        "generate(Path('docs/figures'))\"`).",
        "",
        f"Config: `{_display_path(config_path)}`; {simulation['duration']:g} s recorded after "
        f"{simulation['settle']:g} s settling at {simulation['fs']:g} Hz; signal: vertical "
        "pedestal acceleration (channel y). Amplitudes: single-sided peak amplitudes of the "
        "Hann-windowed spectrum, m/s². Figures: `fig10_ball_fault.png`, "
        "`fig12_compound_fault.png`, `fig14_load.png`, `fig15_defect_size.png`, "
        "`fig16_speed.png`.",
        "",
        *_frequency_section(sims),
        *_spacing_section(sims, spacings, window),
        *_compound_section(sims),
        "## Parameter studies (paper section 5, Figs. 14-16)",
        "",
        "Paper: the amplitudes of fBPFO, fBPB and their harmonics increase with load, defect size "
        "and speed, while the frequencies stay put. Ours (acceleration spectrum):",
        "",
        *_study_summary(results),
        "",
        "The 2x and 3x lines (208-406 Hz) lie near the pedestal resonance (about 175 Hz, "
        "sqrt(k_p/m_p)/2 pi), whose response shapes them as the lines move or the impacts change.",
        "",
    ]
    for result in results:
        lines += _study_section(result, sections)
    return "\n".join(lines)


def _display_path(path: Path) -> str:
    """A bundled config by its name in the source tree (configs/NAME.toml), another as given."""
    if path.resolve().parent == DEFAULT_CONFIG.resolve().parent:
        return f"configs/{path.name}"
    return str(path)


def generate(out_dir: Path, config_path: Path | None = None) -> list[Path]:
    """Write the paper's verification figures (PNG) and `paper_comparison.md` into `out_dir`
    (created if needed), from `config_path` (default: the bundled paper_er16k). Returns the
    paths written."""
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    config_path = DEFAULT_CONFIG if config_path is None else Path(config_path)
    sections = load_config(config_path)
    sims = {fault: simulate_fault(sections, fault) for fault in STUDY_FAULTS}
    duration = sections["simulation"]["duration"]
    windows = {
        "ball": _zoom_window(BALL_WINDOW, duration),
        "compound": _zoom_window(COMPOUND_WINDOW, duration),
    }
    stages = {
        fault: _spacing_stages(
            sims[fault].acceleration[VERTICAL],
            sims[fault].fs,
            count,
            SPACING_LAGS,
            SPACING_MAX_FREQUENCY,
        )
        for fault, count in (("ball", 1), ("compound", 2))
    }
    spacings = {fault: [period for period, _ in stage] for fault, stage in stages.items()}
    ball = sections["defects.ball"]["diameter"] * 1e3
    outer = sections["defects.outer"]["width"] * 1e3
    conditions = f"{sections['operating']['rpm']:g} rpm, {sections['operating']['load']:g} N"
    written = [
        _signal_figure(
            sims["ball"],
            f"Fig. 10 (regenerated): ball fault, {ball:g} mm pit, {conditions}",
            windows["ball"],
            stages["ball"],
            out_dir / BALL_FIGURE,
        ),
        _signal_figure(
            sims["compound"],
            f"Fig. 12 (regenerated): compound fault, {ball:g} mm ball pit + {outer:g} mm "
            f"outer-race spall, {conditions}",
            windows["compound"],
            stages["compound"],
            out_dir / COMPOUND_FIGURE,
        ),
    ]
    results = [parameter_study(sections, study) for study in STUDIES]
    for result in results:
        written.append(_study_figure(result, sections, out_dir / result.study.filename))
    text = _markdown(config_path, sections, sims, spacings, windows["ball"], results)
    written.append(_write_atomic(out_dir / COMPARISON_FILE, lambda path: path.write_text(text)))
    return written
