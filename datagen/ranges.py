"""Range checks of the sections that drive `datagen generate`: ``[dataset]``, ``[randomize]``,
``[background]`` and ``[rig]`` (docs/config.md), beyond the key and type checks of the config
schema (datagen/config.py): ranges [low, high] that are well formed and possible for the
bearing.
Each check raises ValueError naming the section and key, what was expected and what was given;
`datagen.generator.dataset_spec` adds the config's name (ConfigError).
"""

from __future__ import annotations

import math

import numpy as np

from .config import build_spec, check_defect_passes
from .faults import DEFECT_KINDS, class_defects
from .keys import KEYS, Interval
from .rigpath import RIG_QUANTILES, Rig
from .spec import SimulationSpec


def check_range(section: str, key: str, value) -> tuple[float, float]:
    """The range [low, high] `value` of `section.key` as floats, checked: two finite numbers,
    low <= high, both within the key's bound (`datagen.keys.KEYS`)."""
    if not isinstance(value, list) or len(value) != 2 or not _finite_numbers(value):
        raise ValueError(f"{section}.{key} must be a range [low, high] of numbers, got {value!r}")
    low, high = value
    if low > high:
        raise ValueError(f"{section}.{key} is inverted: low {low} > high {high}")
    bound = KEYS[section][key].bound
    if bound.integer and not all(float(v).is_integer() for v in value):
        raise ValueError(f"{section}.{key} must hold integers, got {value!r}")
    if low not in bound or high not in bound:
        raise ValueError(f"{section}.{key} must be {bound}, got {value!r}")
    return float(low), float(high)


def check_value(section: str, key: str, value):
    """`value` of `section.key` checked against the key's bound (`datagen.keys.KEYS`): within
    its Interval or one of its allowed values; ranges [low, high]: `check_range`."""
    row = KEYS[section][key]
    if row.type is list and isinstance(row.bound, Interval):
        return check_range(section, key, value)
    if isinstance(row.bound, Interval) and value not in row.bound:
        raise ValueError(f"{section}.{key} must be {row.bound}, got {value!r}")
    if isinstance(row.bound, tuple) and row.type is str and value not in row.bound:
        raise ValueError(f"{section}.{key} must be one of {', '.join(row.bound)}, got {value!r}")
    return value


def validated_dataset(sections: dict, source: str) -> tuple[tuple[str, ...], np.ndarray]:
    """The [dataset] section's classes (tuple of names) and class weights (normalized float
    array), checked: distinct known classes, weights >= 0 and not all 0, a seed of 64 bits,
    samples and batch > 0; in nominal mode the nominal defects against the bearing
    (`build_spec`, naming `source`)."""
    dataset = sections["dataset"]
    classes = tuple(dataset["classes"])
    for name in classes:
        if not isinstance(name, str):
            raise ValueError(f"dataset.classes must hold names, got {name!r}")
        class_defects(name)
    if not classes or len(set(classes)) != len(classes):
        raise ValueError(f"dataset.classes must be distinct class names, got {classes!r}")
    if not dataset["randomize"]:  # the nominal defects, checked against the bearing
        for kind in DEFECT_KINDS:
            if any(kind in class_defects(name) for name in classes):
                build_spec(sections, kind, source)
    weights = dataset.get("class_weights", [1.0] * len(classes))
    if (
        len(weights) != len(classes)
        or not all(isinstance(w, int | float) and not isinstance(w, bool) for w in weights)
        or not all(math.isfinite(w) and w >= 0 for w in weights)
        or not sum(weights) > 0
    ):
        raise ValueError(
            f"dataset.class_weights must be {len(classes)} finite numbers >= 0, not all 0, "
            f"got {dataset.get('class_weights')!r}"
        )
    for key in ("seed", "samples", "batch"):
        check_value("dataset", key, dataset[key])
    weights = np.asarray(weights, dtype=float)
    return classes, weights / weights.sum()


def check_slowest_speed(classes, randomize: dict, nominal: SimulationSpec) -> None:
    """ValueError where a record at the slowest drawn speed (``randomize.rpm`` low) holds too
    few impacts of a class's defects (`config.check_defect_passes`)."""
    for name in classes:
        check_defect_passes(
            class_defects(name),
            nominal.geometry,
            randomize["rpm"][0],
            nominal.duration,
            f"class {name!r}: randomize.rpm low",
        )


def validated_background(table: dict) -> dict:
    """The [background] section checked: every value within its bound (`check_value`), the
    components distinct names of `datagen.background.COMPONENTS`; ranges as float pairs."""
    ranges = {key: check_value("background", key, value) for key, value in table.items()}
    components = ranges["components"]
    allowed = KEYS["background"]["components"].bound
    if (
        not components
        or not all(isinstance(name, str) for name in components)  # set() needs hashables
        or len(set(components)) != len(components)
        or any(name not in allowed for name in components)
    ):
        raise ValueError(
            f"background.components must be distinct names of {', '.join(allowed)}"
            f", got {components!r}"
        )
    return ranges


def validated_rig(table: dict, fs: float) -> Rig | None:
    """The [rig] section checked against the simulation's rate `fs` (Hz), as a `Rig`
    (datagen/rigpath.py); None where all its lists are empty or ``rig.enabled`` is false. A
    path cepstrum needs at least 2 finite numbers and ``rig.fs`` equal to `fs` (its
    quefrencies are counted at that rate); the kurtosis, one value >= 1 per quantile of
    `RIG_QUANTILES`, rising; the line share, one value in [0, 1) per quantile, rising."""
    cepstrum = table["path_cepstrum"]
    if not table["enabled"] or not (cepstrum or table["kurtosis"] or table["line_share"]):
        return None
    path = None
    if cepstrum:
        if len(cepstrum) < 2 or not _finite_numbers(cepstrum):
            raise ValueError(
                "rig.path_cepstrum must be a list of at least 2 finite numbers (or empty), got "
                f"{len(cepstrum)} values"
            )
        if table.get("fs") != fs:
            raise ValueError(
                f"rig.fs must equal simulation.fs = {fs:g} Hz (the rate the path was estimated "
                f"at), got {table.get('fs')!r}; estimate it again at this rate (datagen "
                "generate --match) or set rig.path_cepstrum = []"
            )
        path = np.array(cepstrum, dtype=float)
    kurtosis = _quantiles(table["kurtosis"], "rig.kurtosis", "kurtosis values >= 1", 1.0, math.inf)
    share = _quantiles(table["line_share"], "rig.line_share", "shares in [0, 1)", 0.0, 1.0)
    return Rig(path, kurtosis, share)


def _quantiles(values: list, key: str, what: str, low: float, high: float) -> np.ndarray | None:
    """`values` as the rig's quantiles (`RIG_QUANTILES`, rising, within [low, high)), None
    where empty; else ValueError naming `key`."""
    if not values:
        return None
    count = RIG_QUANTILES.size
    if (
        len(values) != count
        or not _finite_numbers(values)
        or min(values) < low
        or max(values) >= high
        or any(b < a for a, b in zip(values, values[1:], strict=False))
    ):
        raise ValueError(
            f"{key} must be {count} rising {what} (the quantiles 0, 5, ..., 100 %) or empty, "
            f"got {values!r}"
        )
    return np.array(values, dtype=float)


def _finite_numbers(values: list) -> bool:
    """Whether every value is a finite int or float (not a bool)."""
    return all(
        isinstance(v, int | float) and not isinstance(v, bool) and math.isfinite(v) for v in values
    )


def validated_ranges(table: dict, nominal: SimulationSpec) -> dict:
    """The [randomize] section checked: every value within its bound (`check_value`; ranges
    as float pairs), and against the nominal run `nominal`: defect sizes and the gaps between
    a race's pits below its ball diameter, resonances and speed fluctuations below its fs/2."""
    ranges = {key: check_value("randomize", key, value) for key, value in table.items()}
    ball_diameter = nominal.geometry.ball_diameter
    for key in ("outer_width", "inner_width", "ball_diameter"):
        if ranges[key][1] >= ball_diameter:
            raise ValueError(
                f"randomize.{key} reaches {ranges[key][1]} m, not smaller than the ball "
                f"diameter {ball_diameter} m (an impossible defect)"
            )
    if ranges["pit_gap"][1] >= ball_diameter:
        raise ValueError(
            f"randomize.pit_gap reaches {ranges['pit_gap'][1]} m, not smaller than the ball "
            f"diameter {ball_diameter} m (pits that far apart are separate defects, not one "
            "cluster)"
        )
    nyquist = nominal.fs / 2
    # a faster speed fluctuation is not a speed's (and its time grid overflows mid-run)
    for key in ("resonance_frequency", "speed_fluctuation_frequency"):
        if ranges[key][1] >= nyquist:
            raise ValueError(
                f"randomize.{key} must stay below fs/2 = {nyquist} Hz, got {table[key]!r}"
            )
    return ranges
