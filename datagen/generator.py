"""Randomized, labelled samples: sample i is a pure function of (config, seed, i).

Each sample draws its class and its operating point, defect, system, slip, shaft-rate forces,
transmission path and noise from the ranges of the `[randomize]` config section, simulates the
4-DOF model (integrator.simulate) and passes the pedestal acceleration through the housing and
sensor (sensor.py). Its random stream is `SeedSequence(seed, spawn_key=(i,))`, so a dataset is
bit-identical whatever the number of workers, batches or shards, and any one sample can be
regenerated alone.

With `dataset.randomize = false` every sample uses the nominal `[operating]`, `[defects.*]` and
`[system]` values; only the initial cage, inner-race and pit angles vary (uniform), and there is
no slip, transmission path or noise.
"""

from __future__ import annotations

import math
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, replace

import numpy as np

from .background import (
    TONAL,
    background_conditions,
    draw_background,
    machine_background,
    uniform_draw,
)
from .baseline import HealthyBaseline, apply_path, on_segment, place
from .conditions import MAX_RESONANCES, drawn_conditions
from .config import CHANNELS, ConfigError, build_spec, output_channels
from .defects import DEFECT_ORDER, BallDefect, InnerRaceDefect, OuterRaceDefect, clock_to_angle
from .faults import SIZE_KEYS, class_defects
from .geometry import BearingGeometry, rpm_to_hz
from .integrator import simulate
from .keys import MAX_PITS
from .motion import Motion, drawn_motion
from .ranges import (
    check_slowest_speed,
    validated_background,
    validated_dataset,
    validated_ranges,
    validated_rig,
)
from .rigpath import (
    Rig,
    drawn_path,
    drawn_quantile,
    filtered,
    filtered_with_part,
    path_response,
    snr_for_kurtosis,
    tone_gain,
)
from .sensor import add_noise, measurement_noise, transmission_path, with_noise
from .signals import kurtosis, rms
from .spec import OperatingPoint, SimulationSpec


@dataclass(frozen=True)
class DatasetSpec:
    """A dataset's generator, validated (`dataset_spec` makes it from a config).

    Attributes
    ----------
    sections : dict of str to dict
        The resolved config (`datagen.config.load_config`), stored in every file it writes.
    classes : tuple of str
        The class names, index = label.
    weights : numpy.ndarray
        The probability of each class per sample (``dataset.class_weights``, normalized).
    randomize : dict
        The validated ``[randomize]`` ranges.
    enabled : bool
        ``dataset.randomize``: draw from the ranges (else the nominal values).
    nominal : SimulationSpec
        The healthy bearing at the config's nominal values (its fs, duration, bearing).
    channels : tuple of str
        The output channels, of ``("x", "y")``.
    background : dict or None
        The validated ``[background]`` section where it is enabled (and ``dataset.randomize``
        is on).
    rig : Rig or None
        What `--match` read from a real rig's recordings (``[rig]``, datagen/rigpath.py), where
        set (and ``dataset.randomize`` is on): its transfer path replaces the drawn housing
        resonances, its windows' kurtosis sets each sample's SNR.
    baseline : HealthyBaseline or None
        Real healthy segments to build the samples on (datagen/baseline.py), or None.
    """

    sections: dict
    classes: tuple[str, ...]
    weights: np.ndarray
    randomize: dict
    enabled: bool
    nominal: SimulationSpec
    channels: tuple[str, ...]
    background: dict | None = None
    rig: Rig | None = None
    baseline: HealthyBaseline | None = None

    @property
    def fs(self) -> float:
        """Sampling rate, Hz."""
        return self.nominal.fs

    @property
    def length(self) -> int:
        """Points per channel of a record."""
        return round(self.nominal.duration * self.fs)


def dataset_spec(sections: dict, source: str = "config") -> DatasetSpec:
    """The dataset generator of a resolved config, validated.

    Parameters
    ----------
    sections : dict of str to dict
        Resolved config sections (`datagen.config.load_config`): ``[dataset]`` (samples,
        seed, classes, class_weights, randomize, batch), ``[randomize]``, ``[background]`` and
        the nominal run's sections (docs/config.md).
    source : str
        The config's name in error messages.

    Returns
    -------
    DatasetSpec
        What `generate_sample` and `datagen.dataset.write_range` read.

    Raises
    ------
    ConfigError
        For a bad class list or weight, a range [low, high] that is inverted or impossible for
        the bearing, naming the source and the key.
    """
    try:
        nominal = build_spec(sections, "healthy", source)
        channels = output_channels(sections, source)
        classes, weights = validated_dataset(sections, source)
        randomize = validated_ranges(sections["randomize"], nominal)
        if sections["dataset"]["randomize"]:  # nominal mode: build_spec checks the speed
            check_slowest_speed(classes, randomize, nominal)
        background = validated_background(sections["background"])
        rig = validated_rig(sections["rig"], nominal.fs)
    except ValueError as error:
        if isinstance(error, ConfigError):
            raise
        raise ConfigError(f"{source}: {error}") from None
    enabled = sections["dataset"]["randomize"]
    return DatasetSpec(
        sections,
        classes,
        weights,
        randomize,
        enabled,
        nominal,
        channels,
        background if background["enabled"] and enabled else None,
        rig if enabled else None,
    )


def sample_rng(seed: int, index: int) -> np.random.Generator:
    """The random stream of sample `index`: independent of every other sample's."""
    return np.random.default_rng(np.random.SeedSequence(seed, spawn_key=(index,)))


@dataclass(frozen=True)
class Sample:
    """One generated sample: label index, signal float32 [C, L] (m/s^2), drawn conditions."""

    label: int
    signal: np.ndarray
    conditions: dict


def generate_sample(spec: DatasetSpec, seed: int, index: int, noise: bool = True) -> Sample:
    """One sample of a dataset: draw, simulate, pass through the housing and the sensor.

    Sample `index` is a pure function of (spec, seed, index): its random stream is
    ``SeedSequence(seed, spawn_key=(index,))`` (`sample_rng`), so any sample of a file can be
    regenerated alone, bit for bit.

    Parameters
    ----------
    spec : DatasetSpec
        The generator (`dataset_spec`).
    seed : int
        The dataset's seed (``dataset.seed``).
    index : int
        The sample's index in the dataset.
    noise : bool
        False: leave out the measurement noise, all else unchanged (the noise is drawn last
        from the sample's stream): the clean signal behind the stored one.

    Returns
    -------
    Sample
        ``label`` (index into ``spec.classes``), ``signal`` float32 [C, L] in m/s^2 (C =
        ``spec.channels``, L = ``spec.length``) and ``conditions``, every drawn value by
        name (units: `datagen.conditions.CONDITION_UNITS`). With a healthy baseline
        (``spec.baseline``) it is built on a real healthy segment (`datagen.baseline.place`,
        `datagen.baseline.on_segment`).

    Raises
    ------
    SimulationError
        When the drawn run's integration diverges.
    """
    rng = sample_rng(seed, index)
    label = int(rng.choice(len(spec.classes), p=spec.weights))
    kinds = class_defects(spec.classes[label])
    draw = _draw(spec, rng) if spec.enabled else _nominal(spec, rng)
    if spec.enabled:
        draw.update(_draw_pits(spec.randomize, seed, index))
        if len(kinds) > 1:
            _tie_compound_sizes(draw, kinds, spec.randomize)
    placement = None
    if spec.baseline is not None:  # on a real healthy segment (datagen/baseline.py)
        ratio_db = spec.sections["background"]["ratio_db"]
        placement = place(spec.baseline, seed, index, spec.fs, spec.length, ratio_db, draw["rpm"])
        draw["rpm"] = placement.rpm
        if not kinds:  # the segment itself: nothing simulated
            signal, conditions = on_segment(spec.baseline, placement, None, None)
            return Sample(label, signal.astype(np.float32), conditions)
    if spec.enabled:  # the centrifugal force of the drawn unbalance at the sample's speed
        draw["unbalance_n"] += (
            draw["unbalance_mass_radius"] * (2 * math.pi * rpm_to_hz(draw["rpm"])) ** 2
        )
    setup = _setup(spec, kinds, draw)
    conditions = drawn_conditions(
        draw, kinds, spec.enabled, spec.randomize["speed_fluctuation_kind"]
    )
    signal = _bearing_signal(spec, setup, _motion(spec, setup, draw))
    if placement is not None:
        if spec.baseline.ar is not None:
            signal = apply_path(signal, spec.baseline.ar)
        else:
            signal = _drawn_path(spec, signal, draw)
        signal, conditions = on_segment(spec.baseline, placement, signal, conditions)
    elif spec.enabled:
        rig = spec.rig
        if rig is None or rig.path is None:
            signal = _drawn_path(spec, signal, draw)
        background, tones = _machine_background(spec, seed, index, signal, not kinds, conditions)
        signal = signal + background
        if rig is None:
            if noise:
                signal = add_noise(signal, rng, draw["snr_db"], draw["noise_colour"])
        else:
            noise_rng = rng if noise else None
            signal = _at_rig(spec, seed, index, signal, tones, noise_rng, draw, conditions)
        signal = signal * draw["sensor_gain"]
    return Sample(label, signal.astype(np.float32), conditions)


def _bearing_signal(spec: DatasetSpec, setup: SimulationSpec, motion: Motion | None) -> np.ndarray:
    """The simulated pedestal acceleration of the spec's channels, m/s^2 [C, L]."""
    simulation = simulate(setup, motion)
    return simulation.acceleration[[CHANNELS.index(name) for name in spec.channels]]


def _drawn_path(spec: DatasetSpec, signal: np.ndarray, draw: dict) -> np.ndarray:
    """`signal` through the drawn housing resonances (sensor.transmission_path)."""
    n = int(draw["n_resonances"])
    return transmission_path(
        signal,
        spec.fs,
        [draw[f"resonance_frequency_{k}"] for k in range(1, n + 1)],
        [draw[f"resonance_damping_{k}"] for k in range(1, n + 1)],
        [draw[f"resonance_gain_{k}"] for k in range(1, n + 1)],
    )


PATH_DRAWS = ("path_warp", "path_depth", "path_tilt_db", "path_order")
"""The randomize keys of a sample's variation of the rig's path (datagen/rigpath.py)."""
RIG_DRAWS = (*PATH_DRAWS, "kurtosis_quantile", "line_share_quantile")
"""The randomize keys of a sample's variation around the rig, in draw order; each is also its
stored condition."""


def _at_rig(
    spec: DatasetSpec,
    seed: int,
    index: int,
    signal: np.ndarray,
    tones: np.ndarray,
    rng: np.random.Generator | None,
    draw: dict,
    conditions: dict,
) -> np.ndarray:
    """`signal` [C, L] (the bearing and the background, whose tonal part is `tones` [C, L]) as
    the rig's sensor records it (datagen/rigpath.py): whitened by its own spectral envelope and
    passed through the rig's path varied per sample (`drawn_path`), where the rig has one; plus
    the measurement noise from `rng` (None: none), through the same path, at the SNR that gives
    the kurtosis drawn from the rig's windows (else the drawn ``snr_db``); then the tones scaled
    to the line share drawn from the rig's samples (`tone_gain`), where the rig has one. The
    variation is drawn from a stream of its own (spawn key (index, 4)), so the rest of the
    sample is drawn as without a rig; the draws, the tones' gain and the sample's SNR go to
    `conditions`."""
    rig = spec.rig
    stream = np.random.default_rng(np.random.SeedSequence(seed, spawn_key=(index, 4)))
    draws = {key: uniform_draw(stream, spec.randomize[key]) for key in RIG_DRAWS}
    conditions.update(draws)
    path = None
    if rig.path is not None:
        path = drawn_path(rig.path, *(draws[key] for key in PATH_DRAWS))
        response = path_response(signal, spec.fs, path)
        if rig.line_share is None:  # the tones are not read
            signal = filtered(signal, response)
        else:
            signal, tones = filtered_with_part(signal, tones, response)
        for name in conditions:  # the drawn resonances are not the path
            if name == "n_resonances" or name.startswith("resonance_"):
                conditions[name] = np.nan
    else:
        for key in PATH_DRAWS:
            conditions[key] = np.nan
    snr_db = draw["snr_db"]
    if rig.kurtosis is not None:
        target = drawn_quantile(rig.kurtosis, draws["kurtosis_quantile"])
        clean = float(np.mean(kurtosis(signal)))
        snr_db = snr_for_kurtosis(clean, target, spec.randomize["kurtosis_snr_db"])
        conditions["kurtosis_target"] = target
    else:
        conditions["kurtosis_quantile"] = np.nan
    recorded = signal
    if rng is not None:
        # Through the rig's path the noise is white before it: the path is its floor's shape,
        # and a pink share on top would put a third of its power below 50 Hz, where real
        # recordings (an accelerometer's high-pass) hold a thousandth of theirs.
        colour = draw["noise_colour"] if path is None else 0.0
        noise = measurement_noise(rng, signal.shape, colour)
        if path is not None:
            noise = filtered(noise, path_response(noise, spec.fs, path, whiten=False))
            conditions["noise_colour"] = colour
        recorded = with_noise(signal, noise, snr_db)
    if rig.line_share is None:
        conditions["line_share_quantile"] = np.nan
        conditions["snr_db"] = snr_db
        return recorded
    target = drawn_quantile(rig.line_share, draws["line_share_quantile"])
    gain = tone_gain(tones, recorded - tones, spec.fs, target)
    conditions["line_share_target"] = target
    conditions["tone_gain_db"] = 20 * math.log10(gain)
    vibration = signal + (gain - 1) * tones
    if rng is not None:  # the SNR as recorded, over the vibration with its tones' gain
        snr_db = float(10 * np.log10(np.mean(vibration**2) / np.mean((recorded - signal) ** 2)))
    conditions["snr_db"] = snr_db
    return recorded + (gain - 1) * tones


def with_baseline(spec: DatasetSpec, baseline: HealthyBaseline) -> DatasetSpec:
    """`spec` building its samples on the real healthy segments of `baseline`; its record
    joins the config (section [baseline]), so that `--resume` refuses another baseline.
    Raises ConfigError unless the spec is randomized."""
    if not spec.enabled:
        raise ConfigError(
            "--background: the healthy-baseline mode draws its samples; "
            "set dataset.randomize = true"
        )
    record = {
        "file": baseline.file,
        "sha256": baseline.sha256,
        "recordings": baseline.record()["recordings"],
        "path": baseline.path,
        "speed": baseline.speed,
    }
    return replace(spec, sections={**spec.sections, "baseline": record}, baseline=baseline)


def _machine_background(
    spec: DatasetSpec, seed: int, index: int, bearing: np.ndarray, healthy: bool, conditions: dict
) -> np.ndarray:
    """The machine's background vibration at the housing, m/s^2 [C, L] (datagen/background.py),
    its rms set relative to the bearing's signal `bearing` [C, L] at the sensor: a faulty
    bearing's signal over the background is `background.ratio_db`, so a fault signature
    ranges from buried to dominant; a healthy bearing's own (varying-compliance) vibration is
    `background.healthy_ratio_db` below it, where real healthy machines keep it (the simulated
    faults are a median 22-41 dB above it at the same conditions: docs/config.md). Drawn from
    a stream of its own (spawn key (index, 1)): the rest of the sample is the same with or
    without it.
    Returns (the background, its tonal part: the `TONAL` components), each [C, L]; records its
    draws in `conditions`; zeros (and rms 0) when the background is off."""
    conditions["background_rms"] = 0.0
    if spec.background is None:
        return np.zeros(bearing.shape), np.zeros(bearing.shape)
    ranges = spec.background
    rng = np.random.default_rng(np.random.SeedSequence(seed, spawn_key=(index, 1)))
    ratio_db = uniform_draw(rng, ranges["healthy_ratio_db" if healthy else "ratio_db"])
    shaft_hz = rpm_to_hz(conditions["rpm"])
    draw = draw_background(rng, ranges, spec.randomize, shaft_hz, spec.nominal.geometry, spec.fs)
    components = machine_background(draw, shaft_hz, spec.fs, *bearing.shape)
    # the components are independent but not exactly uncorrelated over a finite record: the
    # sum's own rms sets the exact ratio
    total = sum(components.values())
    scale = rms(bearing) / 10 ** (ratio_db / 20) / rms(total)
    background = total * scale
    conditions.update(background_conditions(draw, components, scale))
    conditions["background_ratio_db"] = ratio_db
    conditions["background_rms"] = float(np.mean(rms(background)))
    return background, sum(components[name] for name in TONAL) * scale


def generate_samples(spec: DatasetSpec, seed: int, indices, workers: int = 1) -> list[Sample]:
    """Samples for `indices`, in order; `workers` threads (the compiled kernel releases the GIL)."""
    indices = list(indices)
    if workers <= 1:
        return [generate_sample(spec, seed, i) for i in indices]
    with ThreadPoolExecutor(max_workers=workers) as pool:
        return list(pool.map(lambda i: generate_sample(spec, seed, i), indices))


def _draw(spec: DatasetSpec, rng: np.random.Generator) -> dict:
    """Every randomized quantity, drawn in a fixed order whatever the class."""
    r = spec.randomize
    tolerance = r["system_tolerance"]

    def scaled(nominal: float) -> float:
        return nominal * (1 + uniform_draw(rng, (-tolerance, tolerance)))

    nominal_system = spec.nominal.system
    draw = {
        "rpm": uniform_draw(rng, r["rpm"]),
        "load_n": uniform_draw(rng, r["load"]),
        "speed_fluctuation": uniform_draw(rng, r["speed_fluctuation"]),
        "speed_fluctuation_frequency": uniform_draw(rng, r["speed_fluctuation_frequency"]),
        "speed_fluctuation_phase": uniform_draw(rng, (0, 2 * math.pi)),
        "outer_width": uniform_draw(rng, r["outer_width"]),
        "outer_depth": uniform_draw(rng, r["outer_depth"]),
        "outer_clock": 6.0 + uniform_draw(rng, (-r["outer_clock_spread"], r["outer_clock_spread"])),
        "inner_width": uniform_draw(rng, r["inner_width"]),
        "inner_depth": uniform_draw(rng, r["inner_depth"]),
        "inner_angle_deg": uniform_draw(rng, (0, 360)),
        "ball_diameter": uniform_draw(rng, r["ball_diameter"]),
        "ball_depth": uniform_draw(rng, r["ball_depth"]),
        "ball_angle_deg": uniform_draw(rng, (0, 360)),
        "ball_strike_probability": uniform_draw(rng, r["ball_strike_probability"]),
        "ball_strike_share": r["ball_strike_share"],
        "cage_angle_deg": uniform_draw(rng, (0, 360)),
        "clearance": uniform_draw(rng, r["clearance"]),
        "hertz_constant": scaled(spec.nominal.contact_constant),
        "shaft_mass": scaled(nominal_system.shaft_mass),
        "pedestal_mass": scaled(nominal_system.pedestal_mass),
        "pedestal_stiffness": scaled(nominal_system.pedestal_stiffness),
        "shaft_damping": scaled(nominal_system.shaft_damping),
        "pedestal_damping": scaled(nominal_system.pedestal_damping),
        "slip": uniform_draw(rng, r["slip"]),
        "slip_correlation": r["slip_correlation"],
        "unbalance_fraction": uniform_draw(rng, r["unbalance_fraction"]),
        "unbalance_phase": uniform_draw(rng, (0, 2 * math.pi)),
        "misalignment_fraction": uniform_draw(rng, r["misalignment_fraction"]),
        "misalignment_phase": uniform_draw(rng, (0, 2 * math.pi)),
        "n_resonances": float(rng.integers(r["resonances"][0], r["resonances"][1] + 1)),
        "snr_db": uniform_draw(rng, r["snr_db"]),
        "noise_colour": uniform_draw(rng, r["noise_colour"]),
        "sensor_gain": uniform_draw(rng, r["sensor_gain"]),
        "motion_seed": int(rng.integers(2**63)),
    }
    for k in range(1, MAX_RESONANCES + 1):
        draw[f"resonance_frequency_{k}"] = uniform_draw(rng, r["resonance_frequency"])
        draw[f"resonance_damping_{k}"] = uniform_draw(rng, r["resonance_damping"])
        draw[f"resonance_gain_{k}"] = uniform_draw(rng, r["resonance_gain"])
    draw["compound_size_ratio"] = uniform_draw(rng, r["compound_size_ratio"])
    draw["unbalance_mass_radius"] = uniform_draw(rng, r["unbalance_mass_radius"])
    for force in ("unbalance", "misalignment"):  # drawn as fractions of the load
        draw[f"{force}_n"] = draw["load_n"] * draw.pop(f"{force}_fraction")
    return draw


RACES = ("outer", "inner")
"""The races whose damage may be several pits (``randomize.outer_pits``, ``inner_pits``)."""


def _draw_pits(ranges: dict, seed: int, index: int) -> dict:
    """Each race's number of pits (``randomize.KIND_pits``) and its further pits' widths,
    depths (within ``KIND_width``, ``KIND_depth``) and gaps to the pit before
    (``pit_gap``), m, as ``KIND_pits``, ``KIND_width_K`` .. (K = 2 .. the number of pits).
    Drawn from a stream of its own (spawn key (index, 3)), in a fixed order and the same
    number of values whatever the counts: the rest of the sample is the same with one pit
    per race or several."""
    rng = np.random.default_rng(np.random.SeedSequence(seed, spawn_key=(index, 3)))
    draw = {}
    for race in RACES:
        low, high = (int(bound) for bound in ranges[f"{race}_pits"])
        draw[f"{race}_pits"] = float(rng.integers(low, high + 1))
        for k in range(2, MAX_PITS + 1):
            pit = {
                f"{race}_width_{k}": uniform_draw(rng, ranges[f"{race}_width"]),
                f"{race}_depth_{k}": uniform_draw(rng, ranges[f"{race}_depth"]),
                f"{race}_gap_{k}": uniform_draw(rng, ranges["pit_gap"]),
            }
            if k <= draw[f"{race}_pits"]:
                draw.update(pit)
    return draw


def _tie_compound_sizes(draw: dict, kinds: tuple[str, ...], ranges: dict) -> None:
    """Size a compound's further defects from its first (in `kinds` order; compound = ball +
    outer: the ball pit): size = first size x compound_size_ratio, kept inside each defect's
    own range. A spall much larger than the pit masks the pit's impacts, and the sample is
    then a single fault in all but its label."""
    first = draw[_size_key(kinds[0])]
    for kind in kinds[1:]:
        key = _size_key(kind)
        draw[key] = float(np.clip(first * draw["compound_size_ratio"], *ranges[key]))


def _size_key(kind: str) -> str:
    """The draw's (and the randomize section's) size of a defect kind, m: 'outer_width', ..."""
    return f"{kind}_{SIZE_KEYS[kind]}"


def _nominal(spec: DatasetSpec, rng: np.random.Generator) -> dict:
    """Nominal conditions; only the initial angles vary."""
    s = spec.sections
    system, operating = spec.nominal.system, spec.nominal.operating
    draw = {
        "rpm": s["operating"]["rpm"],
        "load_n": s["operating"]["load"],
        "outer_width": s["defects.outer"]["width"],
        "outer_depth": s["defects.outer"]["depth"],
        "outer_clock": s["defects.outer"]["clock"],
        "outer_pits": 1.0,
        "inner_width": s["defects.inner"]["width"],
        "inner_depth": s["defects.inner"]["depth"],
        "inner_angle_deg": uniform_draw(rng, (0, 360)),
        "inner_pits": 1.0,
        "ball_diameter": s["defects.ball"]["diameter"],
        "ball_depth": s["defects.ball"]["depth"],
        "ball_angle_deg": uniform_draw(rng, (0, 360)),
        "cage_angle_deg": uniform_draw(rng, (0, 360)),
        "clearance": spec.nominal.geometry.radial_clearance,
        "hertz_constant": spec.nominal.contact_constant,
        "shaft_mass": system.shaft_mass,
        "pedestal_mass": system.pedestal_mass,
        "pedestal_stiffness": system.pedestal_stiffness,
        "shaft_damping": system.shaft_damping,
        "pedestal_damping": system.pedestal_damping,
        "unbalance_n": operating.unbalance,
        "unbalance_phase": operating.unbalance_phase,
        "misalignment_n": operating.misalignment,
        "misalignment_phase": operating.misalignment_phase,
    }
    return draw


_DRAWN_SYSTEM = (
    "shaft_mass",
    "pedestal_mass",
    "pedestal_stiffness",
    "shaft_damping",
    "pedestal_damping",
)
"""The system parameters a sample draws (within randomize.system_tolerance of the nominal)."""


def _setup(spec: DatasetSpec, kinds: tuple[str, ...], draw: dict) -> SimulationSpec:
    """The simulation spec of one sample: the nominal run at the draw's operating point,
    clearance, system, Hertz constant, cage angle and defects."""
    nominal = spec.nominal
    return replace(
        nominal,
        geometry=replace(nominal.geometry, radial_clearance=draw["clearance"]),
        operating=OperatingPoint(
            draw["rpm"],
            draw["load_n"],
            draw["unbalance_n"],
            draw["unbalance_phase"],
            draw["misalignment_n"],
            draw["misalignment_phase"],
        ),
        defects=_defects(kinds, draw, _profiles(spec, kinds), nominal.geometry),
        system=replace(nominal.system, **{name: draw[name] for name in _DRAWN_SYSTEM}),
        hertz_constant=draw["hertz_constant"],
        cage_angle0=math.radians(draw["cage_angle_deg"]),
    )


def _profiles(spec: DatasetSpec, kinds: tuple[str, ...]) -> dict[str, str]:
    """Each defect kind's entry/exit profile: `randomize.profile`, in nominal mode the one of
    its [defects.KIND] section."""
    if spec.enabled:
        return {kind: spec.randomize["profile"] for kind in kinds}
    return {kind: spec.sections[f"defects.{kind}"]["profile"] for kind in kinds}


def _defects(
    kinds: tuple[str, ...], draw: dict, profiles: dict[str, str], geometry: BearingGeometry
) -> tuple:
    """The defects of the kinds `kinds`, in `DEFECT_ORDER`, from the draw's sizes (m), depths
    (m) and positions (outer race: `outer_clock`, clock hours; inner race and ball pit:
    `KIND_angle_deg`, deg) with the entry/exit profiles `profiles`; a race's further pits
    (`KIND_pits` of them) side by side along its track in `geometry` after the first, each
    `KIND_gap_K` m past the one before (`_RaceDefect.beside`); the pit on ball 0 (the cage
    angle is drawn: any ball would do)."""
    defects = []
    for kind in DEFECT_ORDER:
        if kind not in kinds:
            continue
        if kind == "ball":
            angle = math.radians(draw["ball_angle_deg"])
            defects.append(
                BallDefect(draw["ball_diameter"], draw["ball_depth"], 0, angle, profiles[kind])
            )
            continue
        if kind == "outer":
            make, angle = OuterRaceDefect, clock_to_angle(draw["outer_clock"])
        else:
            make, angle = InnerRaceDefect, math.radians(draw["inner_angle_deg"])
        pits = [make(draw[f"{kind}_width"], draw[f"{kind}_depth"], angle, profiles[kind])]
        for k in range(2, int(draw[f"{kind}_pits"]) + 1):
            size = (draw[f"{kind}_{name}_{k}"] for name in ("width", "depth", "gap"))
            pits.append(pits[-1].beside(*size, geometry))
        defects.extend(pits)
    return tuple(defects)


def _motion(spec: DatasetSpec, setup: SimulationSpec, draw: dict) -> Motion | None:
    """The sample's speed fluctuation, cage slip, intermittent pit strikes and the race
    defects' strike shares per passage (`motion.drawn_motion`, from the draw's
    `motion_seed`); None (steady rolling) in nominal mode, which draws none."""
    if not spec.enabled:
        return None
    return drawn_motion(
        setup.geometry,
        setup.operating.rpm,
        setup.settle + setup.duration,
        draw["motion_seed"],
        fluctuation_kind=spec.randomize["speed_fluctuation_kind"],
        fluctuation=draw["speed_fluctuation"],
        fluctuation_frequency=draw["speed_fluctuation_frequency"],
        fluctuation_phase=draw["speed_fluctuation_phase"],
        slip=draw["slip"],
        slip_correlation=draw["slip_correlation"],
        strike_probability=draw["ball_strike_probability"],
        strike_share=draw["ball_strike_share"],
        strike_races=spec.randomize["ball_strike_races"],
        race_strike_share=spec.randomize["race_strike_share"],
        race_defects=sum(defect.kind != "ball" for defect in setup.defects),
    )
