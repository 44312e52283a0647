"""`datagen compare SIM.h5 REAL.h5`: whether a simulated dataset looks like a real machine's,
class by class, on the signature features of its windows (datagen/signature.py).

Both files are cut into the same windows: WINDOW_REVOLUTIONS shaft revolutions at the real file's
median speed (the whole sample where that is longer than the shorter file's samples), as many
as fit in each sample, one after the other. Each window gives one feature vector per channel
(the channels both files have). Real windows are grouped by recording (the condition
``recording``; a file without it, as a simulated one, has each sample its own).

Per class present in both files:

- the real range of each feature: RANGE_PERCENTILES of the real class's windows, pooled over its
  recordings; a feature is *inside* where the simulated class's median lies in it;
- the distance: the energy distance sqrt(2 E|X - Y| - E|X - X'| - E|Y - Y'|) between the
  simulated (X) and real (Y) windows' feature vectors, each feature in units of the real
  class's standard deviation (Székely & Rizzo 2013 [1]; 0 only for equal samples);
- its interval, what a simulation as good as the real data would score: 0 to the INTERVAL
  quantile of the distance between the real windows and a bootstrap resample of its recordings
  (Efron & Tibshirani 1993 [2]: whole recordings are drawn, with replacement, since windows of
  one recording are not independent). A distance within it *fits*.

A class in one file only is listed, not compared.

References
----------
.. [1] G. J. Székely, M. L. Rizzo, "Energy statistics: a class of statistics based on
   distances", J. Stat. Plan. Inference 143 (2013) 1249-1272.
.. [2] B. Efron, R. J. Tibshirani, *An Introduction to the Bootstrap*, Chapman & Hall, 1993,
   ch. 8 (the bootstrap of dependent data by blocks) and ch. 13 (percentile intervals).
.. [3] R. B. Randall, J. Antoni, "Rolling element bearing diagnostics - a tutorial", Mech.
   Syst. Signal Process. 25 (2011) 485-520.
"""

from __future__ import annotations

import json
import math
import tomllib
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from scipy.spatial.distance import cdist

from .faults import FAULTS
from .frontend import MIN_REVOLUTIONS
from .io import Dataset, atomic_output, read_dataset
from .signature import (
    WINDOW_REVOLUTIONS,
    feature_names,
    line_orders,
    order_axis,
    window_signature,
)

RANGE_PERCENTILES = (5.0, 95.0)
"""The real range of a feature: these percentiles of the real class's windows."""
INTERVAL = 0.9
"""Quantile of the bootstrap distances that bounds a fitting simulation's distance."""
REPLICATES = 1000
"""Bootstrap resamples of the real recordings."""
SEED = 0
"""Seed of the bootstrap's draws (the report is a function of the two files)."""
KINEMATIC_FIELDS = ("n_balls", "ball_diameter", "pitch_diameter", "contact_angle")
"""The bearing's fields that set its characteristic orders: both files must agree on them."""
REPORT_NAMES = ("compare.json", "compare.txt")
MARKED = ("1x shaft", "2x shaft", "3x shaft", "FTF", "BPFO", "BPFI", "BSF", "2xBSF")
"""The lines of `signature.line_orders` marked on the figures (their harmonics and sidebands
are features, not marks, to keep the figure readable)."""


class CompareError(ValueError):
    """Two files that cannot be compared; the message names both and the reason."""


@dataclass(frozen=True)
class Signatures:
    """The windows of one file: `features` [N, F] (channels side by side), `ses` [N, C, B]
    (floor units, at `signature.order_axis`), `classes` [N] (class names) and `groups` [N]
    (recording ids, or sample indices where the file has no ``recording``)."""

    features: np.ndarray
    ses: np.ndarray
    classes: np.ndarray
    groups: np.ndarray


def present_classes(data: Dataset) -> list[str]:
    """The classes with at least one sample, FAULTS order first, then by name."""
    names = {data.label_names[i] for i in np.unique(data.labels)}
    order = {name: i for i, name in enumerate(FAULTS)}
    return sorted(names, key=lambda name: (order.get(name, len(FAULTS)), name))


def _speeds(data: Dataset, where: str) -> np.ndarray:
    values, units = data.conditions.get("rpm", (None, None))
    if values is None or units != "rpm" or not np.all(np.isfinite(values) & (values > 0)):
        raise CompareError(f"{where}: needs the condition 'rpm', every sample's speed > 0 in rpm")
    return values


def check_pair(sim: Dataset, real: Dataset, where: str) -> tuple[list[str], list[str]]:
    """The channels and the classes `sim` and `real` share (`where` names both files).

    Raises CompareError for a REAL file that `datagen generate` wrote (the two files swapped,
    most likely), another bearing (its kinematic fields), sampling rate, no common channel or
    class, or a file without speeds."""
    if is_generated(real):
        raise CompareError(
            f"{where}: the real file was written by datagen generate (its config has a "
            "[dataset] section): a simulated dataset; give the simulated file first, "
            "datagen compare SIM.h5 REAL.h5"
        )
    a, b = sim.bearing.to_dict(), real.bearing.to_dict()
    if any(not math.isclose(a[key], b[key], rel_tol=1e-6) for key in KINEMATIC_FIELDS):
        raise CompareError(
            f"{where}: different bearings ({sim.bearing.name!r}: {sim.bearing}; "
            f"{real.bearing.name!r}: {real.bearing})"
        )
    if sim.fs != real.fs:
        raise CompareError(f"{where}: different sampling rates ({sim.fs:g} Hz, {real.fs:g} Hz)")
    channels = [name for name in sim.channels if name in real.channels]
    if not channels:
        raise CompareError(
            f"{where}: no common channel ({', '.join(sim.channels)}; {', '.join(real.channels)})"
        )
    ours, theirs = present_classes(sim), present_classes(real)
    common = [name for name in ours if name in theirs]
    if not common:
        raise CompareError(f"{where}: no common class ({', '.join(ours)}; {', '.join(theirs)})")
    for data in (sim, real):
        _speeds(data, where)
    return channels, common


def is_generated(data: Dataset) -> bool:
    """Whether `data` was written by `datagen generate`: its stored config (TOML) has a
    ``[dataset]`` section, which imports (``[import]``) do not."""
    try:
        return "dataset" in tomllib.loads(data.config or "")
    except tomllib.TOMLDecodeError:
        return False


def common_classes(sim_path: str | Path, real_path: str | Path) -> list[str]:
    """The classes both files hold, read without their signals (`check_pair`'s checks)."""
    sim, real = (read_dataset(path, load_signals=False) for path in (sim_path, real_path))
    return check_pair(sim, real, _pair(sim_path, real_path))[1]


def _pair(sim_path, real_path) -> str:
    return f"{sim_path} against {real_path}"


def window_points(sim: Dataset, real: Dataset, where: str) -> int:
    """WINDOW_REVOLUTIONS revolutions at the real file's median speed, in points, at most the
    shorter file's sample length. Raises CompareError where that holds fewer than the speed
    search's MIN_REVOLUTIONS at the slowest sample's speed, naming the option that makes the
    short file's samples longer."""
    rpm = float(np.median(_speeds(real, "")))
    points = min(round(WINDOW_REVOLUTIONS * 60 / rpm * real.fs), sim.shape[2], real.shape[2])
    slowest = min(float(np.min(_speeds(data, ""))) for data in (sim, real))
    need = math.ceil(MIN_REVOLUTIONS * 60 / slowest * real.fs)
    if points < need:
        fixes = [
            f"the {what} file's samples hold {data.shape[2]} points: {fix}"
            for what, data, fix in (
                ("simulated", sim, "generate longer ones (simulation.duration)"),
                ("real", real, "import it with a larger --length"),
            )
            if data.shape[2] < need
        ]
        raise CompareError(
            f"{where}: windows of {points} points hold fewer than {MIN_REVOLUTIONS} "
            f"revolutions at {slowest:g} rpm, the slowest sample's speed; comparing needs "
            f"samples of at least {need} points ({need / real.fs:g} s); "
            + "; ".join(
                fixes
                or [
                    f"that sample turns below {MIN_REVOLUTIONS}/{WINDOW_REVOLUTIONS} of the real "
                    f"median speed {rpm:g} rpm"
                ]
            )
        )
    return points


def file_signatures(data: Dataset, channels: list[str], points: int) -> Signatures:
    """The signatures of every window of `points` points of every sample of `data` (loaded)."""
    rows = [data.channels.index(name) for name in channels]
    rpm = _speeds(data, "")
    per_sample = data.shape[2] // points
    recordings = data.conditions.get("recording", (np.arange(data.shape[0]), ""))[0]
    features, spectra, samples = [], [], []
    for index, signal in enumerate(data.signals):
        for k in range(per_sample):
            window = signal[rows, k * points : (k + 1) * points]
            values, ses = window_signature(window, data.fs, float(rpm[index]), data.bearing)
            features.append(values.reshape(-1))
            spectra.append(ses)
            samples.append(index)
    samples = np.array(samples)
    return Signatures(
        features=np.array(features),
        ses=np.array(spectra),
        classes=np.array(data.label_names)[data.labels[samples]],
        groups=recordings[samples],
    )


def energy_distance(sim: np.ndarray, real: np.ndarray) -> float:
    """sqrt(2 E|X - Y| - E|X - X'| - E|Y - Y'|) of the rows of `sim` [n, F] and `real` [m, F]
    (Euclidean; V-statistics: 0 for identical samples; Székely & Rizzo 2013 [1])."""
    squared = 2 * cdist(sim, real).mean() - cdist(sim, sim).mean() - cdist(real, real).mean()
    return math.sqrt(max(squared, 0.0))


def bootstrap_bound(real: np.ndarray, groups: np.ndarray, rng: np.random.Generator) -> float | None:
    """The INTERVAL quantile of the energy distance between the rows of `real` [m, F] and
    REPLICATES resamples of them drawn by group (`groups` [m]: recordings, with replacement);
    None for fewer than two groups. Each replicate weighs the groups' summed distances by
    their draw counts, so one m x m distance matrix serves all (Efron & Tibshirani 1993 [2])."""
    names, index = np.unique(groups, return_inverse=True)
    if names.size < 2:
        return None
    member = np.eye(names.size)[index]  # [m, groups]
    sums = member.T @ cdist(real, real) @ member  # summed distances between groups
    sizes = member.sum(axis=0)
    # how often each group is drawn when drawing as many groups as there are, with replacement
    counts = rng.multinomial(names.size, np.full(names.size, 1 / names.size), size=REPLICATES)
    drawn = counts @ sizes  # windows in each resample
    across = (sums.sum(axis=0) @ counts.T) / (real.shape[0] * drawn)
    within_real = sums.sum() / real.shape[0] ** 2
    within_drawn = ((counts @ sums) * counts).sum(axis=1) / drawn**2
    distances = np.sqrt(np.maximum(2 * across - within_real - within_drawn, 0.0))
    return float(np.quantile(distances, INTERVAL))


def range_excess(median: np.ndarray, low: np.ndarray, high: np.ndarray) -> np.ndarray:
    """How far each simulated median lies outside its real range [low, high], in units of the
    range's width (0 inside; 1: one width beyond the nearer end); a range of width 0 counts in
    the feature's own units."""
    width = np.where(high > low, high - low, 1.0)
    return np.maximum(np.maximum(low - median, median - high), 0.0) / width


def class_comparison(
    sim: np.ndarray, real: np.ndarray, groups: np.ndarray, names: list[str], seed: int = SEED
) -> dict:
    """The comparison of one class: `sim` [n, F] and `real` [m, F] feature vectors (`groups`
    [m] the real windows' recordings, `names` [F] the features). Returns a JSON-ready dict:
    the counts, distance, interval, fits, inside / of, the features outside ranked farthest
    first (`range_excess`) and each feature's simulated median, real range and excess (module
    docstring)."""
    low, high = np.percentile(real, RANGE_PERCENTILES, axis=0)
    median = np.median(sim, axis=0)
    inside = (low <= median) & (median <= high)
    excess = range_excess(median, low, high)
    spread = real.std(axis=0)
    scale = np.where(spread > 0, spread, 1.0)  # a constant real feature: its own units
    distance = energy_distance(sim / scale, real / scale)
    bound = bootstrap_bound(real / scale, groups, np.random.default_rng(seed))
    return {
        "sim_windows": int(sim.shape[0]),
        "real_windows": int(real.shape[0]),
        "real_recordings": int(np.unique(groups).size),
        "distance": distance,
        "interval": None if bound is None else [0.0, bound],
        "fits": None if bound is None else bool(distance <= bound),
        "inside": int(inside.sum()),
        "of": len(names),
        "outside": [names[i] for i in np.argsort(-excess, kind="stable") if not inside[i]],
        "features": {
            name: {
                "sim_median": float(median[i]),
                "real_low": float(low[i]),
                "real_high": float(high[i]),
                "inside": bool(inside[i]),
                "excess": float(excess[i]),
            }
            for i, name in enumerate(names)
        },
    }


def compare(sim_path: str | Path, real_path: str | Path) -> tuple[dict, np.ndarray, dict]:
    """The report of `sim_path` against `real_path` (module docstring), the orders [B] of the
    squared envelope spectra and, per compared class, its (simulated, real) spectra
    [windows, C, B] for the figures.

    Raises CompareError (`check_pair`) or io.DatasetError, naming the files."""
    metadata = [read_dataset(path, load_signals=False) for path in (sim_path, real_path)]
    channels, common = check_pair(*metadata, _pair(sim_path, real_path))
    points = window_points(*metadata, _pair(sim_path, real_path))  # before the signals load
    sim, real = (read_dataset(path) for path in (sim_path, real_path))
    ours, theirs = (file_signatures(data, channels, points) for data in (sim, real))
    names = feature_names(real.bearing, real.fs)
    if len(channels) > 1:
        names = [f"{channel} {name}" for channel in channels for name in names]
    classes, spectra = {}, {}
    for name in common:
        a, b = ours.classes == name, theirs.classes == name
        classes[name] = class_comparison(
            ours.features[a], theirs.features[b], theirs.groups[b], names
        )
        spectra[name] = (ours.ses[a], theirs.ses[b])
    report = {
        "sim": str(sim_path),
        "real": str(real_path),
        "bearing": real.bearing.name,
        "fs": real.fs,
        "channels": channels,
        "window_points": points,
        "window_revolutions": points * float(np.median(_speeds(real, ""))) / 60 / real.fs,
        "range_percentiles": list(RANGE_PERCENTILES),
        "interval_quantile": INTERVAL,
        "replicates": REPLICATES,
        "features": names,
        "line_orders": line_orders(real.bearing),
        "classes": classes,
        "sim_only": [name for name in present_classes(sim) if name not in common],
        "real_only": [name for name in present_classes(real) if name not in common],
    }
    return report, order_axis(real.bearing), spectra


def report_text(report: dict) -> str:
    """The report as text: a line per class (features inside, distance, interval), what lies
    outside, the classes of one file only, then each class's feature table."""
    lines = [
        f"datagen compare {report['sim']} (sim) against {report['real']} (real): bearing "
        f"{report['bearing']}, {report['fs']:g} Hz, channels {', '.join(report['channels'])}, "
        f"windows of {report['window_points']} points ({report['window_revolutions']:.3g} "
        "revolutions at the real median speed)",
        f"inside: the sim class's median within the real class's "
        f"{report['range_percentiles'][0]:g}-{report['range_percentiles'][1]:g} % range "
        "(its windows); distance: energy distance of the features in units of the real "
        f"class's standard deviation; fits: within 0 .. the {100 * report['interval_quantile']:g}"
        f" % quantile of real against {report['replicates']} resamples of its recordings",
        "",
        f"{'class':<10} {'sim':>6} {'real':>6} {'rec.':>5} {'inside':>7} {'distance':>9} "
        f"{'interval':>9} fits",
    ]
    for name, row in report["classes"].items():
        bound = "n/a" if row["interval"] is None else f"{row['interval'][1]:.3g}"
        fits = {None: "n/a", True: "yes", False: "no"}[row["fits"]]
        lines.append(
            f"{name:<10} {row['sim_windows']:>6} {row['real_windows']:>6} "
            f"{row['real_recordings']:>5} {row['inside']:>3}/{row['of']:<3} "
            f"{row['distance']:>9.3g} {bound:>9} {fits}"
        )
    lines.append("")
    for name, row in report["classes"].items():
        outside = [
            f"{feature} ({row['features'][feature]['sim_median']:.3g}; real "
            f"{row['features'][feature]['real_low']:.3g} .. "
            f"{row['features'][feature]['real_high']:.3g}; "
            f"{row['features'][feature]['excess']:.2g} ranges out)"
            for feature in row["outside"]
        ]
        lines.append(f"{name} outside, farthest first: {', '.join(outside) or 'none'}")
    for side in ("sim", "real"):
        for name in report[f"{side}_only"]:
            lines.append(f"{name}: in the {side} file only, not compared")
    for name, row in report["classes"].items():
        lines += ["", f"{name}: {'feature':<24} {'sim median':>10} {'real low':>10} {'high':>10}"]
        for feature, values in row["features"].items():
            mark = "" if values["inside"] else "  outside"
            lines.append(
                f"{'':<{len(name) + 2}}{feature:<24} {values['sim_median']:>10.3g} "
                f"{values['real_low']:>10.3g} {values['real_high']:>10.3g}{mark}"
            )
    return "\n".join(lines) + "\n"


def figure_name(name: str) -> str:
    """The PNG file of class `name` (``compare_inner.png``)."""
    return f"compare_{name.replace('+', '_')}.png"


def plot_class(
    name: str, row: dict, orders: np.ndarray, spectra: tuple, lines: dict, path: Path
) -> None:
    """Write class `name`'s figure to `path`, atomically: the mean and 10-90 % range of the
    squared envelope spectrum at `orders`, simulated and real (`spectra`, channels pooled), the
    fundamentals and shaft harmonics of `lines` (`signature.line_orders`) marked; under it
    each feature's simulated median in units of the real range (0 .. 1 inside)."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    figure = Figure(figsize=(11, 9), layout="constrained")
    FigureCanvasAgg(figure)
    ses_axes, feature_axes = figure.subplots(2, 1, height_ratios=(1, 1.3))
    for label, ses, colour in zip(("sim", "real"), spectra, ("tab:blue", "black"), strict=True):
        pooled = ses.reshape(-1, ses.shape[-1])
        low, high = np.percentile(pooled, (10, 90), axis=0)
        ses_axes.fill_between(orders, low, high, color=colour, alpha=0.2, linewidth=0)
        ses_axes.plot(orders, pooled.mean(axis=0), color=colour, linewidth=0.8, label=label)
    for line in MARKED:
        ses_axes.axvline(lines[line], color="tab:red", linewidth=0.6, alpha=0.5)
        ses_axes.text(
            lines[line],
            0.99,
            line,
            rotation=90,
            va="top",
            ha="right",
            fontsize=7,
            transform=ses_axes.get_xaxis_transform(),
        )
    ses_axes.set(
        yscale="log",
        xlim=(0, orders[-1]),
        xlabel="order (multiples of the shaft speed)",
        ylabel="squared envelope / its median",
        title=f"{name}: squared envelope spectrum, mean and 10-90 % of the windows",
    )
    ses_axes.legend(loc="upper right")
    features = list(row["features"])
    position = [
        (values["sim_median"] - values["real_low"])
        / ((values["real_high"] - values["real_low"]) or 1.0)
        for values in row["features"].values()
    ]
    shown = np.clip(position, -2, 3)
    colours = ["tab:blue" if values["inside"] else "tab:red" for values in row["features"].values()]
    feature_axes.axvspan(0, 1, color="0.85")
    feature_axes.barh(np.arange(len(features)), shown, color=colours, height=0.6)
    feature_axes.set_yticks(np.arange(len(features)), features, fontsize=7)
    feature_axes.invert_yaxis()
    feature_axes.set(
        xlim=(-2.1, 3.1),
        xlabel="sim median in units of the real range (grey: inside; clipped to -2 .. 3)",
        title=f"{row['inside']} of {row['of']} features inside; distance "
        f"{row['distance']:.3g}"
        + ("" if row["interval"] is None else f" (interval 0 .. {row['interval'][1]:.3g})"),
    )
    with atomic_output(path) as temporary:
        figure.savefig(temporary, format="png", dpi=100)


def output_names(classes: list[str]) -> list[str]:
    """The files `write_report` writes for the compared `classes`."""
    return [*REPORT_NAMES, *(figure_name(name) for name in classes)]


def write_report(report: dict, orders: np.ndarray, spectra: dict, out: Path) -> list[Path]:
    """Write compare.json, compare.txt and a figure per compared class under `out` (created
    if needed), each atomically; returns the paths."""
    out.mkdir(parents=True, exist_ok=True)
    written = [out / name for name in output_names(list(report["classes"]))]
    for path, text in zip(
        written, (json.dumps(report, indent=1) + "\n", report_text(report)), strict=False
    ):
        with atomic_output(path) as temporary:
            temporary.write_text(text)
    for path, (name, row) in zip(written[2:], report["classes"].items(), strict=True):
        plot_class(name, row, orders, spectra[name], report["line_orders"], path)
    return written
