"""PNG overview of one simulated run: time waveform, a zoom of a few impact periods and the
envelope spectrum with the characteristic defect frequencies and their harmonics marked."""

from __future__ import annotations

from pathlib import Path

from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure
from matplotlib.transforms import blended_transform_factory

from .config import CHANNELS
from .integrator import Simulation
from .io import atomic_output
from .signals import envelope_spectrum

MARKED_LINES = {
    "shaft": ("shaft", "tab:blue"),
    "ftf": ("FTF", "tab:orange"),
    "bpfo": ("BPFO", "tab:green"),
    "bpfi": ("BPFI", "tab:red"),
    "ball": ("2BSF", "tab:purple"),  # ball-defect rate: the pit strikes both races per turn
}
"""Simulation.frequencies key -> (label, colour) of the lines marked on the envelope spectrum."""
HARMONIC_STYLES = {1: "-", 2: "--", 3: ":"}
ZOOM_PERIODS = 4  # periods of the slowest impact rate shown in the zoom
SPECTRUM_SPAN = 5.0  # envelope spectrum up to this multiple of the highest marked frequency
CHANNEL_COLOURS = {"x": "0.55", "y": "black"}


def plot_run(simulation: Simulation, path: str | Path, title: str = "") -> Path:
    """Write a PNG overview of `simulation` (all channels) to `path`, atomically."""
    figure = Figure(figsize=(11, 9), layout="constrained")
    FigureCanvasAgg(figure)
    waveform, zoom, spectrum = figure.subplots(3, 1)
    time = simulation.time
    freqs = simulation.frequencies
    slowest_impacts = min(freqs[key] for key in ("bpfo", "bpfi", "ball"))
    n_zoom = min(time.size, round(ZOOM_PERIODS * simulation.fs / slowest_impacts))
    top = SPECTRUM_SPAN * max(freqs[key] for key in MARKED_LINES)
    peak = 0.0

    for name, accel in zip(CHANNELS, simulation.acceleration, strict=True):
        style = {"color": CHANNEL_COLOURS[name], "linewidth": 0.6, "label": name}
        waveform.plot(time, accel, **style)
        zoom.plot(time[:n_zoom], accel[:n_zoom], **style)
        f, amplitude = envelope_spectrum(accel, simulation.fs)
        shown = f <= top
        spectrum.plot(f[shown], amplitude[shown], **style)
        peak = max(peak, amplitude[shown].max())

    waveform.set(title="Pedestal acceleration", xlabel="time (s)", ylabel="acceleration (m/s$^2$)")
    zoom.set(
        title=f"Zoom: {ZOOM_PERIODS} periods of {1e3 / slowest_impacts:.3g} ms",
        xlabel="time (s)",
        ylabel="acceleration (m/s$^2$)",
    )
    spectrum.set(
        title="Envelope spectrum",
        xlabel="frequency (Hz)",
        ylabel="envelope amplitude (m/s$^2$)",
        xlim=(0, top),
        ylim=(0, 1.3 * peak or 1.0),  # headroom for the line labels
    )
    _mark_lines(spectrum, freqs)
    for axes in (waveform, zoom, spectrum):
        axes.legend(loc="upper right", fontsize=8)
        axes.grid(alpha=0.3)
    if title:
        figure.suptitle(title)
    path = Path(path)
    with atomic_output(path) as temporary:
        figure.savefig(temporary, format="png", dpi=110)
    return path


def _mark_lines(axes, freqs: dict) -> None:
    """Vertical lines at 1x..3x each characteristic frequency, labelled at the top."""
    # x in data units, y in axes fraction: labels stay at the top whatever the amplitudes.
    label_position = blended_transform_factory(axes.transData, axes.transAxes)
    for key, (label, colour) in MARKED_LINES.items():
        for harmonic, linestyle in HARMONIC_STYLES.items():
            frequency = harmonic * freqs[key]
            axes.axvline(
                frequency,
                color=colour,
                linestyle=linestyle,
                linewidth=0.9,
                alpha=0.8,
                label=f"{label} {freqs[key]:.2f} Hz" if harmonic == 1 else None,
            )
            axes.text(
                frequency,
                0.99,
                label if harmonic == 1 else f"{harmonic}x{label}",
                transform=label_position,
                rotation=90,
                va="top",
                ha="right",
                fontsize=7,
                color=colour,
            )
