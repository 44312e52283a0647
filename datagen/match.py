"""`datagen generate --match REAL.h5`: the config values that make a simulation match a real
dataset file (docs/schema.md, e.g. from `diagnosis import cwru|mfpt|manifest`).

What the file states is taken over: the bearing geometry, the sampling rate, the speed range,
the channels and the classes (every class of `datagen.faults.FAULTS` where a sample's label is
`datagen.faults.UNKNOWN`: an unlabelled recording may be any); the resonance range is kept
inside the file's band. From the signals, without their labels, it reads the rig
(datagen/rigpath.py): its transfer path, the spectral envelope of all its recordings
(``rig.path_cepstrum``, which replaces the drawn housing resonances), and the kurtosis of its
windows (``rig.kurtosis``, which sets each sample's SNR) and the share of its samples' power in
discrete lines (``rig.line_share``, which sets the height of each sample's background tones).
The values are `--set` overrides (`as_overrides`), applied after the `--config` file and before
the user's own `--set` options (``--set rig.path_cepstrum=[] --set rig.kurtosis=[] --set
rig.line_share=[]`` keeps the drawn resonances, SNR and tones).
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np

from .config import CHANNELS, GEOMETRY_KEYS, ConfigError, geometry_from_table, load_config
from .contact import combined_contact_constant
from .faults import FAULTS, UNKNOWN, class_defects
from .geometry import BearingGeometry, bearing
from .io import DatasetError, file_sha256, read_dataset
from .rigpath import kurtosis_quantiles, line_share_quantiles, rig_cepstrum
from .signature import WINDOW_REVOLUTIONS

RPM_MARGIN = 0.02
"""The matched speed range is the file's [min, max] rpm widened by this fraction each side
(then rounded outwards to whole rpm), so the measured speeds lie inside the training range and
not on its edge."""
RIG_DIGITS = 6
"""Significant digits of the written rig values (far below their estimation error)."""
RESONANCE_BAND = 0.4
"""Highest resonance frequency, as a fraction of the file's fs: 80 % of Nyquist, below the
roll-off of a recorder's anti-aliasing filter."""
EXPECTED = "a dataset file of docs/schema.md (as written by `diagnosis import`)"


class MatchError(ConfigError):
    """A file that `--match` cannot take values from; the message names it."""


def _bearing_values(geometry: BearingGeometry, table: dict) -> dict[str, object]:
    """bearing.* keys giving exactly `geometry`: its catalogue name alone where it is a
    catalogue entry and the config's [bearing] sets no geometry key, else every geometry key."""
    values: dict[str, object] = {"bearing.name": geometry.name}
    try:
        catalogue = bearing(geometry.name) == geometry
    except KeyError:
        catalogue = False
    if not catalogue or any(key in table for key in GEOMETRY_KEYS):
        fields = geometry.to_dict()
        fields["contact_angle_deg"] = math.degrees(fields.pop("contact_angle"))
        values.update({f"bearing.{key}": fields[key] for key in GEOMETRY_KEYS})
    if "hertz_constant" in table:  # the config's K belongs to its own bearing
        try:
            same = geometry_from_table(table) == geometry
        except ValueError:
            same = False
        if not same:
            values["bearing.hertz_constant"] = combined_contact_constant(geometry)
    return values


def _rpm_range(data, where: str) -> list[float]:
    if "rpm" not in data.conditions:
        raise MatchError(
            f"{where}: no 'rpm' condition; expected conditions/rpm, the shaft speed of every "
            "sample in rpm"
        )
    values, units = data.conditions["rpm"]
    values = values[np.isfinite(values)]
    if units != "rpm" or not values.size or not values.min() > 0:
        raise MatchError(
            f"{where}: condition 'rpm' must hold speeds > 0 in units 'rpm', got units "
            f"{units!r} and {values.size} finite values"
        )
    low, high = values.min() * (1 - RPM_MARGIN), values.max() * (1 + RPM_MARGIN)
    return [float(math.floor(low)), float(math.ceil(high))]


def _classes(data, where: str) -> list[str]:
    """The simulator classes (FAULTS order, then '+' combinations) of the file's samples;
    every class of `FAULTS` where a sample is `UNKNOWN`: an unlabelled recording may be any."""
    present = [data.label_names[i] for i in np.unique(data.labels)]
    if UNKNOWN in present:
        return list(FAULTS)
    known = []
    for name in present:
        try:
            class_defects(name)
        except ValueError:
            continue
        known.append(name)
    if not known:
        raise MatchError(
            f"{where}: no label names a simulator class (labels {', '.join(present)}); "
            f"expected some of {', '.join(FAULTS)} or '+' combinations such as 'inner+outer'"
        )
    order = {name: i for i, name in enumerate(FAULTS)}
    return sorted(known, key=lambda name: order.get(name, len(FAULTS)))


def matched(path: str | Path, sections: dict[str, dict] | None = None) -> dict[str, object]:
    """The 'section.key' -> value overrides that match a simulation to the dataset file `path`.

    `sections`: the resolved config the values will override (default: the built-in defaults),
    for the resonance range, class weights and bearing keys it already sets. Raises MatchError
    naming the file and what was expected."""
    path = Path(path)
    where = f"--match {path}"
    if not path.exists():  # a FIFO or a folder: refused by read_dataset, naming it
        raise MatchError(f"{where}: no such file; expected {EXPECTED}")
    try:
        data = read_dataset(path)
    except DatasetError as error:
        raise MatchError(f"--match: {error}; expected {EXPECTED}") from None
    sections = load_config() if sections is None else sections
    channels = [name for name in data.channels if name in CHANNELS]
    if not channels:
        raise MatchError(
            f"{where}: no channel the simulator has (file: {', '.join(data.channels)}); "
            f"expected some of {', '.join(CHANNELS)}"
        )
    values = {
        **_bearing_values(data.bearing, sections["bearing"]),
        "simulation.fs": data.fs,
        "simulation.channels": channels,
        "randomize.rpm": _rpm_range(data, where),
    }
    band = sections["randomize"].get("resonance_frequency")
    cap = RESONANCE_BAND * data.fs
    if isinstance(band, list) and len(band) == 2 and max(band) > cap:
        values["randomize.resonance_frequency"] = [min(band[0], cap), min(band[1], cap)]
    rows = [data.channels.index(name) for name in channels]
    recordings = data.conditions.get("recording", (None, ""))[0]
    cepstrum = rig_cepstrum(data.signals[:, rows], data.fs, recordings)
    rpm = float(np.nanmedian(data.conditions["rpm"][0]))
    points = min(round(WINDOW_REVOLUTIONS * 60 / rpm * data.fs), data.shape[2])
    values["rig.path_cepstrum"] = _rounded(cepstrum)
    values["rig.fs"] = data.fs
    values["rig.kurtosis"] = _rounded(kurtosis_quantiles(data.signals[:, rows], points))
    values["rig.line_share"] = _rounded(line_share_quantiles(data.signals[:, rows], data.fs))
    classes = _classes(data, where)
    values["dataset.classes"] = classes
    weights = sections["dataset"].get("class_weights")
    if weights is not None:  # keep each class's weight, 1 for a class the config lacks
        own = dict(zip(sections["dataset"]["classes"], weights, strict=False))
        values["dataset.class_weights"] = [float(own.get(name, 1.0)) for name in classes]
    values["match.file"] = path.name
    values["match.sha256"] = file_sha256(path)
    return values


def _rounded(values) -> list[float]:
    return [float(f"{value:.{RIG_DIGITS}g}") for value in values]


def _toml(value) -> str:
    """A TOML value: JSON text of strings, numbers and lists of them is valid TOML."""
    return json.dumps(value)


def _shown(value) -> str:
    """A value as `describe` prints it: a long list (the path's cepstrum) by its length."""
    if isinstance(value, list) and len(value) > 8:
        return f"[{len(value)} values]"
    return _toml(value)


def as_overrides(values: dict[str, object]) -> list[str]:
    """`matched` values as 'section.key=value' overrides for `config.load_config`."""
    return [f"{key}={_toml(value)}" for key, value in values.items()]


def describe(path: str | Path, values: dict[str, object], replaced=()) -> str:
    """One line: what `--match` filled in from `path`, and which keys --set `replaced`."""
    shown = ", ".join(
        f"{key} = {_shown(value)}" for key, value in values.items() if not key.startswith("match.")
    )
    line = f"--match {path} (sha256 {values['match.sha256'][:12]}): {shown}"
    replaced = [key for key in values if key in set(replaced)]
    return line + (f"; replaced by --set: {', '.join(replaced)}" if replaced else "")
