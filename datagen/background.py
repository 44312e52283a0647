"""The machine around the bearing: a background vibration of a running, healthy machine.

A bearing model alone gives a healthy class that no real machine has: a clean varying-compliance
line at the ball-pass rate over sensor noise. Real healthy records carry what the machine
around the bearing adds (Randall & Antoni, "Rolling element bearing diagnostics - a tutorial",
MSSP 25 (2011) 485, sec. 1 and 3.1; Randall, "Vibration-based condition monitoring", Wiley
2011, ch. 2 and 6). `machine_background` synthesizes five components, each drawn per sample:

- ``shaft``: shaft-order harmonics 1x .. Kx (residual unbalance, misalignment, looseness:
  harmonics falling off as k^-decay, phases uniform);
- ``electrical``: the induction motor's tones at the supply frequency f_e and its harmonics,
  2 f_e the strongest (the magnetic pull between stator and rotor pulses at twice the supply
  frequency). f_e = p f_r / (1 - s) for p pole pairs and slip s (induction motor kinematics),
  whether the supply is the grid or an inverter: CWRU's 1797 rpm at 0 hp is p = 2 at s = 0.2 %
  of 60 Hz, Paderborn's 1500 rpm with its 52.5 Hz envelope lines p = 2 at s = 4.8 %;
- ``mesh``: a gear-mesh-like tone at N_teeth x f_r, amplitude-modulated at 1x (1x sidebands,
  a gear's runout), and its second harmonic;
- ``broadband``: white-to-pink Gaussian noise (flow, friction, the drive's broadband forces)
  through a housing path of its own (a direct path and 0-3 resonances from the transmission
  path ranges: it reaches the sensor along other structural paths than the bearing's impacts),
  amplitude-modulated at 1x or at the electrical pulse rate (what a real healthy envelope
  spectrum shows: CWRU's healthy record has its strongest envelope line at 2 f_e = 120 Hz);
- ``impulses``: impacts at a rate that is not a bearing's (the drive's electrical events at f_e
  or 2 f_e, or a shaft-locked knock such as a loose part or a coupling, at a non-bearing order),
  each ringing the background path's resonances, with jittered timing and amplitudes:
  kurtosis without a bearing line. A rate within `BEARING_CLEARANCE` of a bearing defect rate
  or its harmonics (FTF, BPFO, BPFI, BSF, 2 BSF, 1st-3rd) is redrawn, so that impulsive never
  means faulty: only impacts at a bearing's defect rates do.

Each component listed in ``background.components`` is synthesized at unit rms and weighted by
its level drawn uniformly in dB (`background.<component>_db`: a scale without a preferred value
is drawn uniformly on a log scale, so that any component may dominate a sample); the sum is
then scaled to the rms that the generator sets relative to the bearing's own
signal (`background.ratio_db`, `background.healthy_ratio_db`, docs/config.md). All signals in
m/s^2, frequencies in Hz.
"""

from __future__ import annotations

import math

import numpy as np

from ._jit import exact_kernel
from .geometry import BearingGeometry, characteristic_frequencies
from .sensor import pink_noise, transmission_path
from .signals import rms

COMPONENTS = ("shaft", "electrical", "mesh", "broadband", "impulses")
TONAL = ("shaft", "electrical", "mesh")
"""The components made of discrete lines (their tones' height is what a rig's line share sets,
datagen/rigpath.py)."""
BEARING_CLEARANCE = 0.05
"""Relative distance (5 %) that a non-bearing impulse or modulation rate keeps from every
bearing defect rate and its harmonics (orders 1-3 of both)."""
BEARING_RATES = ("ftf", "bpfo", "bpfi", "bsf", "ball")
HARMONICS = 3
BAND_LIMIT = 0.45
"""Tones are kept below this fraction of fs (under the recorder's anti-aliasing roll-off)."""
ELECTRICAL_SHARES = {1: (0.0, 0.5), 2: (1.0, 1.0), 4: (0.0, 0.5), 6: (0.0, 0.25)}
"""Amplitude of the supply harmonic k x f_e relative to the 2 f_e tone, drawn uniformly."""
SHAFT_DECAY = (0.5, 2.0)
"""Exponent of the shaft harmonics' fall-off k^-decay, drawn uniformly."""
MESH_HARMONIC = (0.1, 0.5)
"""Amplitude of the mesh tone's second harmonic relative to the first, drawn uniformly."""
IMPULSE_SPREAD = 0.8
"""Standard deviation of the natural log of the impulses' amplitudes (lognormal)."""
REDRAWS = 50


def bearing_rates(geometry: BearingGeometry, shaft_hz: float) -> np.ndarray:
    """The bearing's defect rates (FTF, BPFO, BPFI, BSF, 2 BSF) at `shaft_hz`, Hz."""
    rates = characteristic_frequencies(geometry, shaft_hz)
    return np.array([rates[name] for name in BEARING_RATES])


def clear_of_bearing(rate: float, rates: np.ndarray, clearance: float = BEARING_CLEARANCE) -> bool:
    """True where no harmonic 1-3 of `rate` (Hz) lies within `clearance` (relative) of a
    harmonic 1-3 of the bearing `rates` (Hz)."""
    own = rate * np.arange(1, HARMONICS + 1)[:, None]
    bearing = (rates[None, :] * np.arange(1, HARMONICS + 1)[:, None]).ravel()
    return bool(np.all(np.abs(own - bearing[None, :]) > clearance * bearing[None, :]))


def electrical_frequency(shaft_hz: float, pole_pairs: int, slip: float) -> float:
    """Supply frequency f_e = p f_r / (1 - s) of an induction motor turning at `shaft_hz` with
    `pole_pairs` p and slip s (fraction), Hz."""
    return pole_pairs * shaft_hz / (1 - slip)


def uniform_draw(rng: np.random.Generator, bounds) -> float:
    """A value drawn uniformly from `bounds` (low, high); low when the range is empty (a fixed
    value given as [x, x])."""
    low, high = bounds
    return float(rng.uniform(low, high)) if high > low else float(low)


def _integer(rng: np.random.Generator, bounds) -> int:
    return int(rng.integers(int(bounds[0]), int(bounds[1]) + 1))


def _unit_rms(x: np.ndarray) -> np.ndarray:
    level = rms(x)
    return x / np.where(level > 0, level, 1.0)


def _resonant_path(x: np.ndarray, fs: float, path: dict, direct: bool) -> np.ndarray:
    """`x` [C, L] through the resonances of `path` (frequency Hz, damping, gain lists), with
    the direct path kept where `direct` (`sensor.transmission_path`)."""
    out = transmission_path(x, fs, path["frequency"], path["damping"], path["gain"])
    return out if direct else out - x


def draw_background(
    rng: np.random.Generator,
    ranges: dict,
    resonance_ranges: dict,
    shaft_hz: float,
    geometry: BearingGeometry,
    fs: float,
) -> dict:
    """Every drawn quantity of one sample's background, in a fixed order.

    `ranges`: the validated ``[background]`` section; `resonance_ranges`: the ``[randomize]``
    section (its resonance ranges give the background path); `shaft_hz`: the sample's shaft
    speed, Hz; `geometry`: the bearing, whose defect rates the impulse and modulation rates
    avoid. Returns a dict of plain numbers and lists; ``shares`` are the components' shares of
    the background power (summing to 1; 0 for a component not listed)."""
    nyquist = BAND_LIMIT * fs
    rates = bearing_rates(geometry, shaft_hz)
    levels = {name: uniform_draw(rng, ranges[f"{name}_db"]) for name in COMPONENTS}
    weights = {
        name: 10 ** (level / 10) if name in ranges["components"] else 0.0
        for name, level in levels.items()
    }
    total = sum(weights.values())
    shares = {name: weight / total for name, weight in weights.items()}
    n_harmonics = max(1, min(_integer(rng, ranges["shaft_harmonics"]), int(nyquist // shaft_hz)))
    pole_pairs = _integer(rng, ranges["pole_pairs"])
    slip = uniform_draw(rng, ranges["motor_slip"])
    f_e = electrical_frequency(shaft_hz, pole_pairs, slip)
    teeth = _integer(rng, ranges["mesh_teeth"])
    while teeth > 1 and teeth * shaft_hz >= nyquist:
        teeth //= 2
    n_resonances = _integer(rng, resonance_ranges["resonances"])
    path = {
        name: [
            uniform_draw(rng, resonance_ranges[f"resonance_{name}"]) for _ in range(n_resonances)
        ]
        for name in ("frequency", "damping", "gain")
    }
    impulse_path = {  # the impacts ring at least one resonance
        name: values if n_resonances else [uniform_draw(rng, resonance_ranges[f"resonance_{name}"])]
        for name, values in path.items()
    }
    # The modulation and impulse rates: electrical (f_e or 2 f_e) or shaft-locked, clear of the
    # bearing's rates; a candidate that falls on one is replaced by a non-bearing shaft order.
    modulation_rate = shaft_hz if rng.random() < 0.5 else 2 * f_e
    if not clear_of_bearing(modulation_rate, rates):
        modulation_rate = shaft_hz
    # 0: f_e, 1: 2 f_e, 2: a shaft order, 3: at random times (Poisson) at such a mean rate
    impulse_kind = int(rng.integers(4))
    impulse_rate = (f_e, 2 * f_e, None, None)[impulse_kind]
    for _ in range(REDRAWS):
        if impulse_rate is not None and clear_of_bearing(impulse_rate, rates):
            break
        impulse_rate = uniform_draw(rng, ranges["impulse_orders"]) * shaft_hz
    return {
        "shares": shares,
        "shaft_harmonics": n_harmonics,
        "shaft_decay": uniform_draw(rng, SHAFT_DECAY),
        "pole_pairs": pole_pairs,
        "motor_slip": slip,
        "electrical_frequency": f_e,
        "electrical_amplitudes": {k: uniform_draw(rng, b) for k, b in ELECTRICAL_SHARES.items()},
        "mesh_teeth": teeth,
        "mesh_frequency": teeth * shaft_hz,
        "mesh_sidebands": uniform_draw(rng, ranges["mesh_sidebands"]),
        "mesh_harmonic": uniform_draw(rng, MESH_HARMONIC),
        "noise_colour": uniform_draw(rng, (0.0, 1.0)),
        "modulation_depth": uniform_draw(rng, ranges["modulation"]),
        "modulation_frequency": modulation_rate,
        "impulse_rate": impulse_rate,
        "impulse_periodic": impulse_kind < 3,
        "impulse_jitter": ranges["impulse_jitter"],
        "path": path,
        "impulse_path": impulse_path,
        "seed": int(rng.integers(2**63)),
    }


def machine_background(
    draw: dict, shaft_hz: float, fs: float, n_channels: int, length: int
) -> dict[str, np.ndarray]:
    """The background components of `draw` (`draw_background`), each float [C, L] at its
    share of unit total power (m/s^2 once the generator scales the sum): name -> signal.
    Components with share 0 are zeros. Channels share the machine's frequencies and draw
    their own phases and noise."""
    rng = np.random.default_rng(draw["seed"])
    t = np.arange(length) / fs
    shape = (n_channels, length)
    shares = draw["shares"]

    oscillators: dict[float, tuple[np.ndarray, np.ndarray]] = {}

    def phases(count: int) -> np.ndarray:
        return rng.uniform(0, 2 * math.pi, (n_channels, count, 1))

    def tones(fundamental: float, orders, amplitudes) -> np.ndarray:
        """sum_k a_k cos(h_k theta + phi_ck), theta = 2 pi f t, for increasing whole orders
        h_k (`_add_tones`): one cosine and one sine in all instead of one per tone."""
        angles = phases(len(orders))[:, :, 0]
        if fundamental not in oscillators:  # the shaft's and the supply's serve twice
            theta = 2 * math.pi * fundamental * t
            oscillators[fundamental] = np.cos(theta), np.sin(theta)
        # math's cos and sin, as before the loop was compiled (NumPy's may differ in the last bit)
        weights = np.empty((n_channels, len(orders), 2))
        for (channel, column), phase in np.ndenumerate(angles):
            amplitude = amplitudes[column]
            weights[channel, column] = amplitude * math.cos(phase), amplitude * math.sin(phase)
        total = np.zeros(shape)
        _add_tones(
            *oscillators[fundamental],
            np.asarray(orders, dtype=np.int64),
            weights[..., 0],
            weights[..., 1],
            total,
        )
        return total

    components = {}
    k = np.arange(1, draw["shaft_harmonics"] + 1)
    components["shaft"] = tones(shaft_hz, k.tolist(), k ** -draw["shaft_decay"])
    f_e = draw["electrical_frequency"]
    kept = {h: a for h, a in draw["electrical_amplitudes"].items() if h * f_e < BAND_LIMIT * fs}
    components["electrical"] = (
        tones(f_e, list(kept), list(kept.values())) if kept else np.zeros(shape)
    )
    mesh = draw["mesh_frequency"]
    second = draw["mesh_harmonic"] if 2 * mesh < BAND_LIMIT * fs else 0.0
    carrier = tones(mesh, [1, 2], [1.0, second])
    components["mesh"] = carrier * (1 + tones(shaft_hz, [1], [draw["mesh_sidebands"]]))
    white = rng.standard_normal(shape)
    noise = math.sqrt(1 - draw["noise_colour"]) * _unit_rms(white) + math.sqrt(
        draw["noise_colour"]
    ) * pink_noise(rng, shape)
    shaped = _resonant_path(noise, fs, draw["path"], direct=True)
    rate = draw["modulation_frequency"]  # 1x or 2 f_e
    base, order = (f_e, 2) if np.isclose(rate, 2 * f_e) and rate != shaft_hz else (rate, 1)
    components["broadband"] = shaped * (1 + tones(base, [order], [draw["modulation_depth"]]))
    components["impulses"] = _impulse_train(rng, draw, fs, shape)
    return {
        name: math.sqrt(shares[name]) * _unit_rms(signal) if shares[name] > 0 else np.zeros(shape)
        for name, signal in components.items()
    }


@exact_kernel
def _add_tones(cos_1, sin_1, orders, cos_weights, sin_weights, total):
    """Add sum_k cos_weights[c, k] cos(h_k theta) - sin_weights[c, k] sin(h_k theta) to each
    channel c of `total` [C, L], from cos(theta), sin(theta) [L] and increasing whole orders
    h_k >= 1: cos(h theta) and sin(h theta) by the Chebyshev recurrence x_(h+1) = 2 cos(theta)
    x_h - x_(h-1). Compiled (one pass over the record instead of several array passes per
    order, the background's main cost), without fast-math: the bits are those of the same
    arithmetic in NumPy."""
    n_channels, length = total.shape
    for i in range(length):
        twice = 2.0 * cos_1[i]
        cos_h, sin_h, cos_prev, sin_prev = cos_1[i], sin_1[i], 1.0, 0.0
        reached = 1
        for k in range(orders.shape[0]):
            for _ in range(orders[k] - reached):
                cos_prev, cos_h = cos_h, -cos_prev + twice * cos_h
                sin_prev, sin_h = sin_h, -sin_prev + twice * sin_h
            reached = orders[k]
            for channel in range(n_channels):
                total[channel, i] += cos_weights[channel, k] * cos_h
                total[channel, i] -= sin_weights[channel, k] * sin_h


def _impulse_train(rng: np.random.Generator, draw: dict, fs: float, shape) -> np.ndarray:
    """Impacts every 1 / impulse_rate s (timing jittered by impulse_jitter of a period), or at
    random times at that mean rate where not `impulse_periodic` (a Poisson process: sporadic
    knocks, no line), with lognormal amplitudes, each ringing the resonances of the impulse
    path. The train starts before the record so that the first impacts' ringing is already
    under way."""
    n_channels, length = shape
    period = 1 / draw["impulse_rate"]
    lead = int(0.05 * fs)
    count = int((length + lead) / fs / period) + 2
    if draw["impulse_periodic"]:
        times = (np.arange(count) + rng.uniform(0, 1)) * period
        times += rng.normal(0, draw["impulse_jitter"] * period, count)
    else:
        times = np.cumsum(rng.exponential(period, count))
    positions = np.round(times * fs).astype(int)
    keep = (positions >= 0) & (positions < length + lead)
    train = np.zeros((n_channels, length + lead))
    amplitudes = rng.lognormal(0.0, IMPULSE_SPREAD, (n_channels, count))
    for channel in range(n_channels):
        np.add.at(train[channel], positions[keep], amplitudes[channel, keep])
    return _resonant_path(train, fs, draw["impulse_path"], direct=False)[:, lead:]


def background_conditions(draw: dict, components: dict[str, np.ndarray], scale: np.ndarray) -> dict:
    """The per-sample conditions of a background (docs/schema.md): each component's rms in the
    stored signal (m/s^2, the channels' mean, after `scale` [C, 1]) and the drawn frequencies."""
    conditions = {
        f"background_{name}_rms": float(np.mean(rms(signal * scale)))
        for name, signal in components.items()
    }
    conditions.update(
        background_shaft_harmonics=float(draw["shaft_harmonics"]),
        background_electrical_frequency=draw["electrical_frequency"],
        background_pole_pairs=float(draw["pole_pairs"]),
        background_motor_slip=draw["motor_slip"],
        background_mesh_frequency=draw["mesh_frequency"],
        background_modulation_frequency=draw["modulation_frequency"],
        background_modulation_depth=draw["modulation_depth"],
        background_impulse_rate=draw["impulse_rate"],
        background_impulse_periodic=float(draw["impulse_periodic"]),
        n_background_resonances=float(len(draw["path"]["frequency"])),
    )
    for name, values in draw["path"].items():
        for k, value in enumerate(values, start=1):
            conditions[f"background_resonance_{name}_{k}"] = value
    return conditions
