"""The stored conditions of a generated sample: every per-sample quantity under ``conditions/``
of a `datagen generate` file, its unit, and which of them apply to a sample (docs/schema.md).

A condition is NaN where it does not apply to the sample: the quantities of a defect its class
lacks, the pits beyond a race's number of pits, the resonances beyond its number of
resonances, and, in nominal mode
(``dataset.randomize = false``), everything that only a randomized sample draws.
"""

from __future__ import annotations

import math

import numpy as np

from .background import COMPONENTS as BACKGROUND_COMPONENTS
from .defects import clock_to_angle
from .faults import DEFECT_KINDS
from .keys import MAX_PITS, MAX_RESONANCES, drawn_units


def _further_pits(race: str) -> dict[str, str]:
    """The conditions of a race's further pits 2 .. MAX_PITS: width, depth and gap to the pit
    before (m)."""
    return {
        f"{race}_{quantity}_{k}": "m"
        for k in range(2, MAX_PITS + 1)
        for quantity in ("width", "depth", "gap")
    }


CONDITION_UNITS: dict[str, str] = {
    **drawn_units("rpm"),
    **drawn_units("load"),
    **drawn_units("speed_fluctuation"),
    **drawn_units("speed_fluctuation_frequency"),
    **drawn_units("outer_width"),
    **drawn_units("outer_depth"),
    "outer_angle_deg": "deg",
    **drawn_units("outer_pits"),
    **_further_pits("outer"),
    **drawn_units("inner_width"),
    **drawn_units("inner_depth"),
    "inner_angle_deg": "deg",
    **drawn_units("inner_pits"),
    **_further_pits("inner"),
    **drawn_units("ball_diameter"),
    **drawn_units("ball_depth"),
    "ball_angle_deg": "deg",
    **drawn_units("ball_strike_probability"),
    **drawn_units("compound_size_ratio"),
    "cage_angle_deg": "deg",
    **drawn_units("clearance"),
    "hertz_constant": "N/m^1.5",
    "shaft_mass": "kg",
    "pedestal_mass": "kg",
    "pedestal_stiffness": "N/m",
    "shaft_damping": "N s/m",
    "pedestal_damping": "N s/m",
    **drawn_units("slip"),
    "speed_fluctuation_phase_deg": "deg",
    "unbalance_n": "N",
    "unbalance_phase_deg": "deg",
    **drawn_units("unbalance_mass_radius"),
    "misalignment_n": "N",
    "misalignment_phase_deg": "deg",
    **drawn_units("resonances"),
    **drawn_units("resonance_frequency", MAX_RESONANCES),
    **drawn_units("resonance_damping", MAX_RESONANCES),
    **drawn_units("resonance_gain", MAX_RESONANCES),
    "background_ratio_db": "dB",
    "background_rms": "m/s^2",
    **{f"background_{name}_rms": "m/s^2" for name in BACKGROUND_COMPONENTS},
    "background_shaft_harmonics": "1",
    "background_electrical_frequency": "Hz",
    "background_pole_pairs": "1",
    "background_motor_slip": "1",
    "background_mesh_frequency": "Hz",
    "background_modulation_frequency": "Hz",
    "background_modulation_depth": "1",
    "background_impulse_rate": "Hz",
    "background_impulse_periodic": "1",
    "baseline_sample": "1",
    "baseline_offset_s": "s",
    "n_background_resonances": "1",
    **{f"background_resonance_frequency_{k}": "Hz" for k in range(1, MAX_RESONANCES + 1)},
    **{f"background_resonance_damping_{k}": "1" for k in range(1, MAX_RESONANCES + 1)},
    **{f"background_resonance_gain_{k}": "1" for k in range(1, MAX_RESONANCES + 1)},
    **drawn_units("path_warp"),
    **drawn_units("path_depth"),
    **drawn_units("path_tilt_db"),
    **drawn_units("path_order"),
    **drawn_units("kurtosis_quantile"),
    "kurtosis_target": "1",
    **drawn_units("line_share_quantile"),
    "line_share_target": "1",
    "tone_gain_db": "dB",
    **drawn_units("snr_db"),
    **drawn_units("noise_colour"),
    **drawn_units("sensor_gain"),
}
"""Every per-sample quantity stored under conditions/, in storage order, with its unit (that of
its [randomize] key, `datagen.keys.drawn_units`, where it is one drawn from a range)."""

SENSOR_CONDITIONS = ("snr_db", "noise_colour", "sensor_gain")
"""The conditions of the measurement chain (noise and sensor gain): NaN on a real healthy
segment, which carries its own (datagen/baseline.py)."""


def no_conditions() -> dict[str, float]:
    """Every condition NaN: a sample that no drawn quantity describes."""
    return {name: np.nan for name in CONDITION_UNITS}


def drawn_conditions(
    draw: dict, kinds: tuple[str, ...], randomized: bool, fluctuation_kind: str
) -> dict[str, float]:
    """The stored conditions of a sample's `draw` (datagen/generator.py: every drawn value by
    name, angles of the phases in rad, the outer-race position as a clock position), for the
    defect kinds `kinds` of its class; `randomized`: drawn from [randomize] (else nominal:
    the quantities of the path and the motion stay NaN); `fluctuation_kind`:
    ``randomize.speed_fluctuation_kind`` ("none": no fluctuation, amplitude 0)."""
    conditions = no_conditions()
    for name in CONDITION_UNITS:
        if name in draw:
            conditions[name] = float(draw[name])
    conditions["outer_angle_deg"] = math.degrees(clock_to_angle(draw["outer_clock"])) % 360
    for name in ("speed_fluctuation_phase", "unbalance_phase", "misalignment_phase"):
        if name in draw:
            conditions[f"{name}_deg"] = math.degrees(draw[name])
    if len(kinds) < 2:
        conditions["compound_size_ratio"] = np.nan
    for kind in DEFECT_KINDS:  # defect quantities only where the class has that defect
        if kind not in kinds:
            for name in conditions:
                if name.startswith(f"{kind}_"):
                    conditions[name] = np.nan
    if not randomized:
        return conditions
    for k in range(int(draw["n_resonances"]) + 1, MAX_RESONANCES + 1):
        for name in ("frequency", "damping", "gain"):
            conditions[f"resonance_{name}_{k}"] = np.nan
    if fluctuation_kind == "none":
        conditions["speed_fluctuation"] = 0.0
        conditions["speed_fluctuation_frequency"] = np.nan
    return conditions
