"""The config keys: one declarative row per key of every section (docs/config.md).

Each row gives the key's type, default, unit and bound, and for a quantity that `datagen
generate` draws per sample, the name of the condition it stores (datagen/conditions.py), in the
spirit of scikit-learn's ``_parameter_constraints``. From the rows come the config schema and
defaults (datagen/config.py: `SCHEMA`, `DEFAULTS`), the range checks of the sections that
drive `datagen generate` (datagen/ranges.py), the units of the drawn conditions, and the check
of docs/config.md's tables (tests/test_keys.py). A bound of None: the section's own builder
checks the value (the physics dataclasses of datagen/spec.py and datagen/defects.py, or a
check of datagen/ranges.py that needs the bearing).

A key whose unit is not SI, or whose meaning differs from that of a key of the same name in
another section, says its unit in its name (``randomize.unbalance_fraction``: a fraction of
the load, where ``operating.unbalance`` is in N); `RENAMED` lists the names it replaced, which
a config is refused with.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from .background import COMPONENTS as BACKGROUND_COMPONENTS
from .defects import PROFILES
from .faults import FAULTS
from .motion import FLUCTUATION_KINDS, STRIKE_RACES
from .spec import MAX_RPM

MAX_RESONANCES = 3
"""The most housing resonances of a sample's transmission path (``randomize.resonances``): the
number of ``resonance_*_K`` conditions stored."""
MAX_PITS = 3
"""The most pits of a race's damage (``randomize.outer_pits``, ``inner_pits``): the further
pits' ``outer_width_K`` .. conditions are stored for K = 2 .. MAX_PITS."""
NO_DEFAULT = None
"""A key without a default: absent from the resolved config unless a file or --set gives it."""


@dataclass(frozen=True)
class Interval:
    """The numbers from `low` to `high` (None: unbounded), each end included where `closed`
    says ("both", "left", "right" or "neither"); `integer`: whole numbers only."""

    low: float | None = None
    high: float | None = None
    closed: str = "both"
    integer: bool = False
    text: str | None = None
    """How the messages write the bound, where not as `str` makes it."""

    def __contains__(self, value: float) -> bool:
        if self.low is not None:
            if value < self.low or (value == self.low and self.closed in ("right", "neither")):
                return False
        if self.high is not None:
            if value > self.high or (value == self.high and self.closed in ("left", "neither")):
                return False
        return math.isfinite(value)

    def __str__(self) -> str:
        """The bound as the error messages say it: '> 0', '>= 1', 'in [0, 1)'."""
        if self.text is not None:
            return self.text
        left = self.closed in ("both", "left")
        right = self.closed in ("both", "right")
        if self.high is None:
            return f"{'>=' if left else '>'} {self.low:g}"
        if self.low is None:
            return f"{'<=' if right else '<'} {self.high:g}"
        return f"in {'[' if left else '('}{self.low:g}, {self.high:g}{']' if right else ')'}"


POSITIVE = Interval(0, None, "neither")
NON_NEGATIVE = Interval(0, None)
UNIT_INTERVAL = Interval(0, 1)


@dataclass(frozen=True)
class Key:
    """One config key: its `type` (int values are accepted where it is float; list: a range
    [low, high] in the [randomize] and [background] sections), `default` (NO_DEFAULT: none),
    `unit` (as docs/config.md writes it; "-" for none), `bound` (an Interval both ends of a
    range must lie in, a tuple of the allowed values, or None: checked elsewhere) and, for a
    quantity drawn per sample, the name of the stored `condition` (its unit: `unit`)."""

    type: type
    default: object = NO_DEFAULT
    unit: str = "-"
    bound: Interval | tuple | None = None
    condition: str | None = None


GEOMETRY = {
    "n_balls": Key(int),
    "ball_diameter": Key(float, unit="m"),
    "pitch_diameter": Key(float, unit="m"),
    "contact_angle_deg": Key(float, unit="deg"),
    "inner_groove_curvature": Key(float),
    "outer_groove_curvature": Key(float),
    "radial_clearance": Key(float, unit="m"),
    "youngs_modulus": Key(float, unit="Pa"),
    "poisson_ratio": Key(float),
}
"""The [bearing] keys of a user-defined geometry (datagen.geometry.BearingGeometry)."""

KEYS: dict[str, dict[str, Key]] = {
    "bearing": {
        "name": Key(str, "ER-16K"),
        "hertz_constant": Key(float, unit="N/m^1.5"),
        **GEOMETRY,
    },
    "system": {
        "shaft_mass": Key(float, unit="kg"),
        "pedestal_mass": Key(float, unit="kg"),
        "shaft_stiffness": Key(float, unit="N/m"),
        "pedestal_stiffness": Key(float, unit="N/m"),
        "shaft_damping": Key(float, unit="N s/m"),
        "pedestal_damping": Key(float, unit="N s/m"),
        "contact_damping": Key(float, unit="N s/m"),
    },
    "operating": {
        "rpm": Key(float, 1750.0, "rev/min"),
        "load": Key(float, 50.0, "N"),
        "unbalance": Key(float, 0.0, "N"),
        "unbalance_phase_deg": Key(float, 0.0, "deg"),
        "misalignment": Key(float, 0.0, "N"),
        "misalignment_phase_deg": Key(float, 0.0, "deg"),
    },
    "defects.outer": {
        "width": Key(float, 1.2e-3, "m"),
        "depth": Key(float, 0.25e-3, "m"),
        "clock": Key(float, 6.0, "clock hours"),
        "profile": Key(str, "rectangular", bound=PROFILES),
    },
    "defects.inner": {
        "width": Key(float, 1.2e-3, "m"),
        "depth": Key(float, 0.25e-3, "m"),
        "angle_deg": Key(float, 0.0, "deg"),
        "profile": Key(str, "rectangular", bound=PROFILES),
    },
    "defects.ball": {
        "diameter": Key(float, 1.2e-3, "m"),
        "depth": Key(float, 0.2e-3, "m"),
        "ball": Key(int, 0),
        "angle_deg": Key(float, 0.0, "deg"),
        "profile": Key(str, "rectangular", bound=PROFILES),
    },
    "simulation": {
        "fs": Key(float, 25600.0, "Hz"),
        "duration": Key(float, 1.0, "s"),
        "length": Key(int, unit="points"),
        "settle": Key(float, 0.2, "s"),
        "max_step": Key(float, 1e-5, "s"),
        "cage_angle_deg": Key(float, 0.0, "deg"),
        "channels": Key(list, ["x", "y"]),
    },
    "dataset": {
        "samples": Key(int, 100, bound=POSITIVE),
        "seed": Key(int, 0, bound=Interval(0, 2**64 - 1, text="in [0, 2**64 - 1]")),
        "classes": Key(list, list(FAULTS)),
        "class_weights": Key(list),
        "randomize": Key(bool, True),
        "batch": Key(int, 32, bound=POSITIVE),
    },
    # Ranges [low, high] drawn uniformly per sample; see docs/config.md for their meaning.
    "randomize": {
        "rpm": Key(list, [1500.0, 1900.0], "rpm", Interval(0, MAX_RPM, "right"), "rpm"),
        "load": Key(list, [20.0, 150.0], "N", POSITIVE, "load_n"),
        "speed_fluctuation": Key(list, [0.0, 0.003], "1", NON_NEGATIVE, "speed_fluctuation"),
        "speed_fluctuation_kind": Key(str, "sine", bound=FLUCTUATION_KINDS),
        "speed_fluctuation_frequency": Key(
            list, [0.2, 5.0], "Hz", POSITIVE, "speed_fluctuation_frequency"
        ),
        "outer_width": Key(list, [0.1e-3, 1.5e-3], "m", POSITIVE, "outer_width"),
        "outer_depth": Key(list, [0.05e-3, 0.3e-3], "m", POSITIVE, "outer_depth"),
        "outer_clock_spread": Key(float, 1.0, "h", Interval(0, 6)),
        "outer_pits": Key(list, [1, 1], "-", Interval(1, MAX_PITS, integer=True), "outer_pits"),
        "inner_width": Key(list, [0.1e-3, 1.5e-3], "m", POSITIVE, "inner_width"),
        "inner_depth": Key(list, [0.05e-3, 0.3e-3], "m", POSITIVE, "inner_depth"),
        "inner_pits": Key(list, [1, 1], "-", Interval(1, MAX_PITS, integer=True), "inner_pits"),
        "pit_gap": Key(list, [0.0, 1.0e-3], "m", NON_NEGATIVE),
        "ball_diameter": Key(list, [0.1e-3, 1.5e-3], "m", POSITIVE, "ball_diameter"),
        "ball_depth": Key(list, [0.05e-3, 0.3e-3], "m", POSITIVE, "ball_depth"),
        "ball_strike_probability": Key(
            list, [0.5, 1.0], "1", UNIT_INTERVAL, "ball_strike_probability"
        ),
        "ball_strike_share": Key(list, [1.0, 1.0], "1", UNIT_INTERVAL),
        "ball_strike_races": Key(str, "together", bound=STRIKE_RACES),
        "race_strike_share": Key(list, [1.0, 1.0], "1", UNIT_INTERVAL),
        "compound_size_ratio": Key(list, [0.5, 1.25], "1", POSITIVE, "compound_size_ratio"),
        "profile": Key(str, "rectangular", bound=PROFILES),
        "clearance": Key(list, [2e-6, 10e-6], "m", NON_NEGATIVE, "clearance"),
        "system_tolerance": Key(float, 0.1, "1", Interval(0, 1, "left")),
        "slip": Key(list, [0.01, 0.02], "1", NON_NEGATIVE, "slip"),
        "slip_correlation": Key(float, 1.0, "passages", POSITIVE),
        "resonances": Key(
            list, [1, 3], "-", Interval(0, MAX_RESONANCES, integer=True), "n_resonances"
        ),
        "resonance_frequency": Key(list, [1500.0, 5000.0], "Hz", POSITIVE, "resonance_frequency"),
        "resonance_damping": Key(list, [0.02, 0.08], "1", POSITIVE, "resonance_damping"),
        "resonance_gain": Key(list, [0.5, 3.0], "1", NON_NEGATIVE, "resonance_gain"),
        "unbalance_fraction": Key(list, [0.0, 0.2], "1", NON_NEGATIVE),
        "unbalance_mass_radius": Key(
            list, [0.0, 0.0], "kg m", NON_NEGATIVE, "unbalance_mass_radius"
        ),
        "misalignment_fraction": Key(list, [0.0, 0.1], "1", NON_NEGATIVE),
        "path_warp": Key(list, [-0.05, 0.05], "1", Interval(-0.5, 0.5, "neither"), "path_warp"),
        "path_depth": Key(list, [0.8, 1.25], "1", POSITIVE, "path_depth"),
        "path_tilt_db": Key(list, [-3.0, 3.0], "dB", Interval(), "path_tilt_db"),
        "path_order": Key(list, [0.5, 1.0], "1", Interval(0, 1, "right"), "path_order"),
        "kurtosis_quantile": Key(list, [0.0, 1.0], "1", UNIT_INTERVAL, "kurtosis_quantile"),
        "line_share_quantile": Key(list, [0.0, 1.0], "1", UNIT_INTERVAL, "line_share_quantile"),
        "snr_db": Key(list, [-10.0, 30.0], "dB", Interval(), "snr_db"),
        "kurtosis_snr_db": Key(list, [-15.0, 40.0], "dB", Interval()),
        "noise_colour": Key(list, [0.0, 1.0], "1", UNIT_INTERVAL, "noise_colour"),
        "sensor_gain": Key(list, [0.8, 1.25], "1", POSITIVE, "sensor_gain"),
    },
    # The machine background of `datagen generate` (datagen/background.py, docs/config.md).
    # Off by default (the benchmark's configs/default.toml has none); configs/generic.toml
    # turns it on and gives every value's source.
    "background": {
        "enabled": Key(bool, False),
        "ratio_db": Key(list, [-5.0, 20.0], "dB", Interval()),
        "healthy_ratio_db": Key(list, [-35.0, -10.0], "dB", Interval()),
        "components": Key(list, list(BACKGROUND_COMPONENTS), bound=BACKGROUND_COMPONENTS),
        "shaft_db": Key(list, [-20.0, 0.0], "dB", Interval()),
        "electrical_db": Key(list, [-20.0, 0.0], "dB", Interval()),
        "mesh_db": Key(list, [-20.0, 0.0], "dB", Interval()),
        "broadband_db": Key(list, [-10.0, 0.0], "dB", Interval()),
        "impulses_db": Key(list, [-20.0, 0.0], "dB", Interval()),
        "shaft_harmonics": Key(list, [1, 8], "-", Interval(1, None, integer=True)),
        "pole_pairs": Key(list, [1, 3], "-", Interval(1, None, integer=True)),
        "motor_slip": Key(list, [0.0, 0.05], "1", Interval(0, 1, "left")),
        "mesh_teeth": Key(list, [12, 60], "-", Interval(1, None, integer=True)),
        "mesh_sidebands": Key(list, [0.0, 0.5], "1", UNIT_INTERVAL),
        "modulation": Key(list, [0.0, 0.5], "1", UNIT_INTERVAL),
        "impulse_orders": Key(list, [0.5, 12.0], "orders", POSITIVE),
        "impulse_jitter": Key(float, 0.02, "periods", Interval(0, 0.5, "left")),
    },
    # The rig as its recordings show it (datagen/rigpath.py), written by `datagen generate
    # --match FILE` from the file's signals, without labels: the cepstrum of its spectral
    # envelope at the rate `fs` (empty: the drawn housing resonances of [randomize] instead)
    # and quantiles of its windows' kurtosis (empty: the SNR drawn from randomize.snr_db;
    # else each sample's set within randomize.kurtosis_snr_db) and of its samples' line share
    # (empty: the background's tones as drawn);
    # `enabled = false` (a config's choice) leaves all three unused.
    "rig": {
        "enabled": Key(bool, True),
        "path_cepstrum": Key(list, [], "ln(power)"),
        "fs": Key(float, NO_DEFAULT, "Hz", POSITIVE),
        "kurtosis": Key(list, [], "1"),
        "line_share": Key(list, [], "1"),
    },
    # Written by `datagen generate --background FILE` (datagen/baseline.py): the real healthy
    # recordings the samples are built on. A record: the segments are read from the file.
    "baseline": {
        "file": Key(str),
        "sha256": Key(str),
        "recordings": Key(list),
        "path": Key(str),
        "speed": Key(str),
    },
    # Written by `datagen generate --match FILE` (datagen/match.py): which real dataset the
    # values came from. A record only: the matched values are in their own sections.
    "match": {"file": Key(str), "sha256": Key(str)},
}
"""Every section's keys, in the order of the resolved config."""

RECORDS = ("baseline", "match")
"""Sections that a command writes as a record, with no defaults."""

RENAMED: dict[str, dict[str, str]] = {
    "randomize": {"unbalance": "unbalance_fraction", "misalignment": "misalignment_fraction"},
}
"""Former key names -> their new names, per section: a config that uses one is refused."""


def drawn_units(key: str, count: int = 1) -> dict[str, str]:
    """The stored condition(s) of the [randomize] key `key` with their unit: one, or `count`
    numbered ``CONDITION_1`` .. ``CONDITION_count`` (one per housing resonance)."""
    row = KEYS["randomize"][key]
    if count == 1:
        return {row.condition: row.unit if row.unit != "-" else "1"}
    return {f"{row.condition}_{k}": row.unit for k in range(1, count + 1)}
