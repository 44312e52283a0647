"""TOML configuration of a simulation: loading, validation, overrides, and model objects.

Units are SI (m, kg, N, s, Hz, N/m, N s/m, Pa) except angles, which are given in degrees in keys
ending in ``_deg``, and the outer-race defect position, given as a clock position (``clock``,
12 = top, 3 = +x, 6 = bottom). Every section and key is listed in SCHEMA; unknown keys, wrong
types and impossible values raise ConfigError with the file, the key and what is allowed.
See docs/config.md for the key-by-key reference.
"""

from __future__ import annotations

import copy
import math
import tomllib
from dataclasses import dataclass
from pathlib import Path

import tomli_w

from .defects import PROFILES, BallDefect, InnerRaceDefect, OuterRaceDefect, clock_to_angle
from .geometry import BearingGeometry, bearing
from .integrator import OperatingPoint, Simulation, simulate
from .model import SystemParameters

FAULTS = ("healthy", "inner", "outer", "ball", "compound")
"""Fault names in label order, the same as the generator's default classes: compound = ball +
outer race (the reference paper's case)."""
FAULT_DEFECTS = {
    "healthy": (),
    "outer": ("outer",),
    "inner": ("inner",),
    "ball": ("ball",),
    "compound": ("ball", "outer"),
}


class ConfigError(ValueError):
    """A configuration is malformed or names an impossible setup."""


_GEOMETRY_KEYS = {
    "n_balls": int,
    "ball_diameter": float,
    "pitch_diameter": float,
    "contact_angle_deg": float,
    "inner_groove_curvature": float,
    "outer_groove_curvature": float,
    "radial_clearance": float,
    "youngs_modulus": float,
    "poisson_ratio": float,
}

SCHEMA: dict[str, dict[str, type]] = {
    "bearing": {"name": str, "hertz_constant": float, **_GEOMETRY_KEYS},
    "system": {
        "shaft_mass": float,
        "pedestal_mass": float,
        "shaft_stiffness": float,
        "pedestal_stiffness": float,
        "shaft_damping": float,
        "pedestal_damping": float,
        "contact_damping": float,
    },
    "operating": {
        "rpm": float,
        "load": float,
        "unbalance": float,
        "unbalance_phase_deg": float,
        "misalignment": float,
        "misalignment_phase_deg": float,
    },
    "defects.outer": {"width": float, "depth": float, "clock": float, "profile": str},
    "defects.inner": {"width": float, "depth": float, "angle_deg": float, "profile": str},
    "defects.ball": {
        "diameter": float,
        "depth": float,
        "ball": int,
        "angle_deg": float,
        "profile": str,
    },
    "simulation": {
        "fs": float,
        "duration": float,
        "length": int,
        "settle": float,
        "max_step": float,
        "cage_angle_deg": float,
        "channels": list,
    },
    "dataset": {
        "samples": int,
        "seed": int,
        "classes": list,
        "class_weights": list,
        "randomize": bool,
        "batch": int,
    },
    "randomize": {
        "rpm": list,
        "load": list,
        "speed_fluctuation": list,
        "speed_fluctuation_kind": str,
        "speed_fluctuation_frequency": list,
        "outer_width": list,
        "outer_depth": list,
        "outer_clock_spread": float,
        "inner_width": list,
        "inner_depth": list,
        "ball_diameter": list,
        "ball_depth": list,
        "ball_strike_probability": list,
        "ball_strike_share": list,
        "compound_size_ratio": list,
        "profile": str,
        "clearance": list,
        "system_tolerance": float,
        "slip": list,
        "slip_correlation": float,
        "resonances": list,
        "resonance_frequency": list,
        "resonance_damping": list,
        "resonance_gain": list,
        "unbalance": list,
        "misalignment": list,
        "snr_db": list,
        "noise_colour": list,
        "sensor_gain": list,
    },
    # The machine background of `datagen generate` (datagen/background.py, docs/config.md).
    "background": {
        "enabled": bool,
        "ratio_db": list,
        "healthy_ratio_db": list,
        "components": list,
        "shaft_db": list,
        "electrical_db": list,
        "mesh_db": list,
        "broadband_db": list,
        "impulses_db": list,
        "shaft_harmonics": list,
        "pole_pairs": list,
        "motor_slip": list,
        "mesh_teeth": list,
        "mesh_sidebands": list,
        "modulation": list,
        "impulse_orders": list,
        "impulse_jitter": float,
    },
    # Written by `datagen generate --background FILE` (datagen/baseline.py): the real healthy
    # recordings the samples are built on. A record: the segments are read from the file.
    "baseline": {"file": str, "sha256": str, "recordings": list, "path": str},
    # Written by `datagen generate --match FILE` (datagen/match.py): which real dataset the
    # values came from. A record only: the matched values are in their own sections.
    "match": {"file": str, "sha256": str},
}
"""Allowed keys per section and their types (int values are accepted where float is). The
`dataset` and `randomize` sections drive `datagen generate` (datagen/generator.py); `match`
records the file of `datagen generate --match`."""

DEFAULTS: dict[str, dict] = {
    "bearing": {"name": "ER-16K"},
    "system": {},
    "operating": {
        "rpm": 1750.0,
        "load": 50.0,
        "unbalance": 0.0,
        "unbalance_phase_deg": 0.0,
        "misalignment": 0.0,
        "misalignment_phase_deg": 0.0,
    },
    "defects.outer": {"width": 1.2e-3, "depth": 0.25e-3, "clock": 6.0, "profile": "rectangular"},
    "defects.inner": {
        "width": 1.2e-3,
        "depth": 0.25e-3,
        "angle_deg": 0.0,
        "profile": "rectangular",
    },
    "defects.ball": {
        "diameter": 1.2e-3,
        "depth": 0.2e-3,
        "ball": 0,
        "angle_deg": 0.0,
        "profile": "rectangular",
    },
    "simulation": {
        "fs": 25600.0,
        "duration": 1.0,
        "settle": 0.2,
        "max_step": 1e-5,
        "cage_angle_deg": 0.0,
        "channels": ["x", "y"],
    },
    "dataset": {
        "samples": 100,
        "seed": 0,
        "classes": ["healthy", "inner", "outer", "ball", "compound"],
        "randomize": True,
        "batch": 32,
    },
    # Ranges [low, high] drawn uniformly per sample; see docs/config.md for their meaning.
    "randomize": {
        "rpm": [1500.0, 1900.0],
        "load": [20.0, 150.0],
        "speed_fluctuation": [0.0, 0.003],
        "speed_fluctuation_kind": "sine",
        "speed_fluctuation_frequency": [0.2, 5.0],
        "outer_width": [0.1e-3, 1.5e-3],
        "outer_depth": [0.05e-3, 0.3e-3],
        "outer_clock_spread": 1.0,
        "inner_width": [0.1e-3, 1.5e-3],
        "inner_depth": [0.05e-3, 0.3e-3],
        "ball_diameter": [0.1e-3, 1.5e-3],
        "ball_depth": [0.05e-3, 0.3e-3],
        "ball_strike_probability": [0.5, 1.0],
        "ball_strike_share": [1.0, 1.0],
        "compound_size_ratio": [0.5, 1.25],
        "profile": "rectangular",
        "clearance": [2e-6, 10e-6],
        "system_tolerance": 0.1,
        "slip": [0.01, 0.02],
        "slip_correlation": 1.0,
        "resonances": [1, 3],
        "resonance_frequency": [1500.0, 5000.0],
        "resonance_damping": [0.02, 0.08],
        "resonance_gain": [0.5, 3.0],
        "unbalance": [0.0, 0.2],
        "misalignment": [0.0, 0.1],
        "snr_db": [-10.0, 30.0],
        "noise_colour": [0.0, 1.0],
        "sensor_gain": [0.8, 1.25],
    },
    # Off by default (the benchmark's configs/default.toml has none); configs/generic.toml
    # turns it on and gives every value's source.
    "background": {
        "enabled": False,
        "ratio_db": [-5.0, 20.0],
        "healthy_ratio_db": [-35.0, -10.0],
        "components": ["shaft", "electrical", "mesh", "broadband", "impulses"],
        "shaft_db": [-20.0, 0.0],
        "electrical_db": [-20.0, 0.0],
        "mesh_db": [-20.0, 0.0],
        "broadband_db": [-10.0, 0.0],
        "impulses_db": [-20.0, 0.0],
        "shaft_harmonics": [1, 8],
        "pole_pairs": [1, 3],
        "motor_slip": [0.0, 0.05],
        "mesh_teeth": [12, 60],
        "mesh_sidebands": [0.0, 0.5],
        "modulation": [0.0, 0.5],
        "impulse_orders": [0.5, 12.0],
        "impulse_jitter": 0.02,
    },
}

CHANNELS = ("x", "y")


def _flatten(document: dict, source: str) -> dict[str, dict]:
    """Nested TOML tables -> {'section' or 'section.sub': {key: value}}."""
    sections: dict[str, dict] = {}
    for name, table in document.items():
        if not isinstance(table, dict):
            raise ConfigError(
                f"{source}: top-level key {name!r} must be a [section]; "
                f"allowed sections: {', '.join(SCHEMA)}"
            )
        scalars = {k: v for k, v in table.items() if not isinstance(v, dict)}
        if scalars or name in SCHEMA:
            sections[name] = scalars
        for sub, subtable in table.items():
            if isinstance(subtable, dict):
                sections[f"{name}.{sub}"] = subtable
    return sections


def _check_value(section: str, key: str, value, source: str):
    expected = SCHEMA[section][key]
    if expected is float and isinstance(value, int) and not isinstance(value, bool):
        value = float(value)
    if not isinstance(value, expected) or (isinstance(value, bool) and expected is not bool):
        raise ConfigError(
            f"{source}: {section}.{key} must be of type {expected.__name__}, got {value!r}"
        )
    if expected is float and not math.isfinite(value):
        raise ConfigError(f"{source}: {section}.{key} must be finite, got {value!r}")
    return value


def validate(sections: dict[str, dict], source: str = "config") -> dict[str, dict]:
    """Check section and key names and value types; returns a copy with ints promoted."""
    checked: dict[str, dict] = {}
    for section, table in sections.items():
        if section not in SCHEMA:
            raise ConfigError(
                f"{source}: unknown section [{section}]; allowed: {', '.join(SCHEMA)}"
            )
        checked[section] = {}
        for key, value in table.items():
            if key not in SCHEMA[section]:
                raise ConfigError(
                    f"{source}: unknown key {section}.{key}; allowed: {', '.join(SCHEMA[section])}"
                )
            checked[section][key] = _check_value(section, key, value, source)
    return checked


def _merge(base: dict[str, dict], extra: dict[str, dict]) -> dict[str, dict]:
    merged = copy.deepcopy(base)
    for section, table in extra.items():
        merged.setdefault(section, {}).update(table)
    return merged


def parse_override(text: str) -> tuple[str, str, object]:
    """'section.key=value': the value in TOML syntax; a bare word, or any value of a text key
    (such as bearing.name=6204), is taken as text."""
    if "=" not in text:
        raise ConfigError(f"--set {text!r}: expected section.key=value")
    path, raw = (part.strip() for part in text.split("=", 1))
    if "." not in path:
        raise ConfigError(f"--set {text!r}: expected section.key=value")
    section, key = path.rsplit(".", 1)
    try:
        value = tomllib.loads(f"v = {raw}")["v"]
    except tomllib.TOMLDecodeError:
        value = raw
    if SCHEMA.get(section, {}).get(key) is str and not isinstance(value, str):
        value = raw
    return section, key, value


def load_config(path: str | Path | None = None, overrides=()) -> dict[str, dict]:
    """Read a TOML config (or only the defaults if `path` is None), apply `overrides`
    ('section.key=value'), validate, and return the resolved sections."""
    source = str(path) if path is not None else "defaults"
    sections: dict[str, dict] = {}
    if path is not None:
        try:
            text = Path(path).read_text()
        except OSError as error:
            raise ConfigError(f"{source}: cannot read config: {error.strerror}") from None
        try:
            sections = _flatten(tomllib.loads(text), source)
        except tomllib.TOMLDecodeError as error:
            raise ConfigError(f"{source}: malformed TOML: {error}") from None
    checked = validate(sections, source)
    for override in overrides:  # each checked on its own: a later one must not hide it
        section, key, value = parse_override(override)
        checked = _merge(checked, validate({section: {key: value}}, f"--set {override}"))
    return _merge(DEFAULTS, checked)


def to_toml(sections: dict[str, dict]) -> str:
    """Resolved sections -> TOML text (nested tables for dotted section names)."""
    document: dict = {}
    for section, table in sections.items():
        node = document
        for part in section.split("."):
            node = node.setdefault(part, {})
        node.update(table)
    return tomli_w.dumps(document)


@dataclass(frozen=True)
class SimulationSetup:
    """Everything `integrator.simulate` needs, built from a config and a fault name."""

    geometry: BearingGeometry
    operating: OperatingPoint
    defects: tuple
    system: SystemParameters
    options: dict  # keyword arguments of simulate()
    channels: tuple[str, ...]
    fault: str

    def run(self) -> Simulation:
        """Simulate this setup."""
        return simulate(self.geometry, self.operating, self.defects, self.system, **self.options)


def _geometry(table: dict) -> BearingGeometry:
    """A catalogue bearing (bearing.name) with any geometry key overriding it, or a fully
    user-defined bearing when n_balls, ball_diameter and pitch_diameter are all given."""
    fields = {k: v for k, v in table.items() if k in _GEOMETRY_KEYS}
    if "contact_angle_deg" in fields:
        fields["contact_angle"] = math.radians(fields.pop("contact_angle_deg"))
    if all(k in fields for k in ("n_balls", "ball_diameter", "pitch_diameter")):
        return BearingGeometry(name=table.get("name", "custom"), **fields)
    try:
        base = bearing(table.get("name", ""))
    except KeyError as error:
        raise ValueError(
            f"bearing.name: {error.args[0]} (or give n_balls, ball_diameter and "
            f"pitch_diameter for a user-defined bearing)"
        ) from None
    return BearingGeometry(**{**base.to_dict(), **fields})


def build_setup(sections: dict[str, dict], fault: str, source: str = "config") -> SimulationSetup:
    """Model objects for `fault` (one of FAULTS) from resolved config sections; physical
    impossibilities (negative load, a defect wider than the ball, ...) raise ConfigError."""
    if fault not in FAULTS:
        raise ConfigError(f"unknown fault {fault!r}; allowed: {', '.join(FAULTS)}")
    try:
        geometry = _geometry(sections["bearing"])
        system = SystemParameters(**sections.get("system", {}))
        op = sections["operating"]
        operating = OperatingPoint(op["rpm"], op["load"])
        defects = tuple(
            _defect(kind, sections[f"defects.{kind}"], geometry) for kind in FAULT_DEFECTS[fault]
        )
        sim = sections["simulation"]
        channels = tuple(sim["channels"])
        if (
            not channels
            or any(c not in CHANNELS for c in channels)
            or len(set(channels)) != len(channels)
        ):
            raise ValueError(
                f"simulation.channels must be a non-empty list of distinct "
                f"{', '.join(CHANNELS)}, got {sim['channels']!r}"
            )
        for key in ("fs", "duration", "max_step"):
            if not sim[key] > 0:
                raise ValueError(f"simulation.{key} must be > 0, got {sim[key]!r}")
        if not sim["settle"] >= 0:
            raise ValueError(f"simulation.settle must be >= 0 s, got {sim['settle']!r}")
        if "length" in sim and not sim["length"] > 0:
            raise ValueError(f"simulation.length must be > 0 samples, got {sim['length']!r}")
        options = {
            # a length in samples, when given, sets the duration
            "duration": sim["length"] / sim["fs"] if "length" in sim else sim["duration"],
            "fs": sim["fs"],
            "settle": sim["settle"],
            "max_step": sim["max_step"],
            "cage_angle0": math.radians(sim["cage_angle_deg"]),
            "hertz_constant": _hertz(sections["bearing"]),
            "unbalance": op["unbalance"],
            "unbalance_phase": math.radians(op["unbalance_phase_deg"]),
            "misalignment": op["misalignment"],
            "misalignment_phase": math.radians(op["misalignment_phase_deg"]),
        }
    except ValueError as error:
        raise ConfigError(f"{source}: {error}") from None
    return SimulationSetup(geometry, operating, defects, system, options, channels, fault)


def _hertz(table: dict):
    value = table.get("hertz_constant")
    if value is not None and not value > 0:
        raise ValueError(f"bearing.hertz_constant must be > 0 N/m^1.5, got {value!r}")
    return value


def _defect(kind: str, table: dict, geometry: BearingGeometry):
    if table.get("profile", "rectangular") not in PROFILES:
        raise ValueError(
            f"defects.{kind}.profile must be one of {', '.join(PROFILES)}, got {table['profile']!r}"
        )
    try:
        if kind == "outer":
            defect = OuterRaceDefect(
                table["width"], table["depth"], clock_to_angle(table["clock"]), table["profile"]
            )
        elif kind == "inner":
            defect = InnerRaceDefect(
                table["width"], table["depth"], math.radians(table["angle_deg"]), table["profile"]
            )
        else:
            defect = BallDefect(
                table["diameter"],
                table["depth"],
                table["ball"],
                math.radians(table["angle_deg"]),
                table["profile"],
            )
        defect.pack(geometry)  # validates sizes against the bearing
    except ValueError as error:
        raise ValueError(f"defects.{kind}: {error}") from None
    return defect
