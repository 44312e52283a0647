"""The simulation spec: frozen, validated dataclasses that say everything one run depends on.

A `SimulationSpec` holds the bearing (geometry.BearingGeometry), the operating point, the
defects (defects.py), the lumped system parameters and the sampled record; each checks its
values when it is made, and the spec checks that its defects fit its bearing. The configs
(config.py) and the generator (generator.py) build specs, `datagen.integrator.simulate` and
`datagen.reference.simulate_reference` run them, and `datagen.model.pack` turns one into the
packed arrays of the compiled kernel. Units are SI, angles in rad.
"""

from __future__ import annotations

import math
from dataclasses import KW_ONLY, asdict, dataclass

from .contact import combined_contact_constant
from .defects import Defect, check_fits
from .geometry import BearingGeometry

DEFAULT_MAX_STEP = 1e-5
"""Largest internal RK4 step, s (convergence study: tests/test_convergence.py)."""


def _check_finite(key: str, value: float, unit: str) -> None:
    if not math.isfinite(value):
        raise ValueError(f"{key} must be a finite number ({unit}), got {value!r}")


MAX_RPM = 1e6
"""The fastest shaft speed accepted, rev/min: beyond any rolling bearing (the fastest spindle
bearings turn a few 1e5 rev/min). A faster one overflows the shaft-rate forces mid-run."""
MAX_SETTLE = 3600.0
"""The longest settling accepted, s: the model's transients decay within a second, and a far
longer one runs for days (or overflows the count of points to simulate)."""


@dataclass(frozen=True)
class OperatingPoint:
    """The operating point of a run: speed, load and the shaft-rate forces.

    Parameters
    ----------
    rpm : float
        Shaft speed, rev/min (> 0, at most `MAX_RPM`).
    load : float
        Radial load carried by the bearing, N (> 0, downward: the load zone is at 6 o'clock).
    unbalance : float
        Amplitude of the rotating unbalance force on the shaft at 1x shaft speed, N.
    unbalance_phase : float
        Its phase at shaft angle 0, rad.
    misalignment : float
        Amplitude of the misalignment force on the shaft at 2x shaft speed, N.
    misalignment_phase : float
        Its phase at shaft angle 0, rad.

    Raises
    ------
    ValueError
        For a speed or load <= 0 or a value that is not finite.
    """

    rpm: float
    load: float
    unbalance: float = 0.0
    unbalance_phase: float = 0.0
    misalignment: float = 0.0
    misalignment_phase: float = 0.0

    def __post_init__(self):
        if not 0 < self.rpm <= MAX_RPM:
            raise ValueError(f"operating.rpm must be in (0, {MAX_RPM:g}] rev/min, got {self.rpm!r}")
        if not (self.load > 0 and math.isfinite(self.load)):
            raise ValueError(f"operating.load must be a finite number > 0 N, got {self.load!r}")
        for force in ("unbalance", "misalignment"):
            _check_finite(f"operating.{force}", getattr(self, force), "N")
            _check_finite(f"operating.{force} phase", getattr(self, f"{force}_phase"), "rad")


@dataclass(frozen=True)
class SystemParameters:
    """Lumped masses, stiffnesses and dampings of the shaft + pedestal system.

    The defaults: the pedestal values and the shaft damping of the 4-DOF shaft-pedestal
    literature for this rig class (docs/physics.md, configs/paper_er16k.toml).

    Parameters
    ----------
    shaft_mass : float
        m_s, kg: the effective mass moving with the inner race at the contact frequencies,
        about 1 kg on the reference paper's rig.
    pedestal_mass : float
        m_p, kg.
    shaft_stiffness : float
        k_s, N/m, of the shaft to its static position (0: the shaft is held by the bearing).
    pedestal_stiffness : float
        k_p, N/m.
    shaft_damping, pedestal_damping : float
        c_s, c_p, N s/m.
    contact_damping : float
        c_c, N s/m, along the contact normal of each loaded ball (0: none).

    Raises
    ------
    ValueError
        For a mass or the pedestal stiffness <= 0, another value < 0, or one not finite.

    References
    ----------
    .. [1] The reference paper, [1] of docs/physics.md (Shock and Vibration 2020,
       article 8861899): the system these parameters describe.
    """

    shaft_mass: float = 1.0
    pedestal_mass: float = 12.638
    shaft_stiffness: float = 0.0
    pedestal_stiffness: float = 15.1e6
    shaft_damping: float = 1376.8
    pedestal_damping: float = 2210.7
    contact_damping: float = 0.0

    def __post_init__(self):
        for name, value in asdict(self).items():
            positive = name in ("shaft_mass", "pedestal_mass", "pedestal_stiffness")
            if not (value > 0 if positive else value >= 0) or not math.isfinite(value):
                bound = "> 0" if positive else ">= 0"
                raise ValueError(f"system.{name} must be finite and {bound}, got {value!r}")


@dataclass(frozen=True)
class SimulationSpec:
    """One run of the bearing model: everything `datagen.integrator.simulate` needs.

    Parameters
    ----------
    geometry : BearingGeometry
        The bearing, its radial clearance included.
    operating : OperatingPoint
        Speed, load and shaft-rate forces.
    defects : sequence of OuterRaceDefect, InnerRaceDefect or BallDefect
        The localized defects, combined by the sum of their drops (kept as a tuple; empty: a
        healthy bearing). Each must fit the bearing.
    system : SystemParameters
        Masses, stiffnesses and dampings.
    fs : float
        Sampling rate of the record, Hz (keyword only, like the rest).
    duration : float
        Length of the record, s, after `settle` s of settling that are discarded.
    settle : float
        Settling time simulated before the record, s (at most `MAX_SETTLE`).
    max_step : float
        Largest internal RK4 step, s (default `DEFAULT_MAX_STEP`, from the convergence study).
    hertz_constant : float or None
        Overrides the load-deflection constant K of Q = K delta^1.5, N/m^1.5 (None: K from the
        geometry and material, `contact_constant`).
    cage_angle0 : float
        Cage angle (that of ball 0) at t = 0, rad.

    Raises
    ------
    ValueError
        For a value out of range, or a defect that does not fit the bearing.

    References
    ----------
    .. [1] The reference paper, [1] of docs/physics.md (Shock and Vibration 2020,
       article 8861899).
    .. [2] B. J. Hamrock, D. E. Brewe, "Simplified solution for stresses and deformations",
       J. Lubrication Technology 105 (1983) 171-177 (the default K).
    """

    geometry: BearingGeometry
    operating: OperatingPoint
    defects: tuple[Defect, ...] = ()
    system: SystemParameters = SystemParameters()
    _: KW_ONLY
    fs: float = 25_600.0
    duration: float = 1.0
    settle: float = 0.2
    max_step: float = DEFAULT_MAX_STEP
    hertz_constant: float | None = None
    cage_angle0: float = 0.0

    def __post_init__(self):
        object.__setattr__(self, "defects", tuple(self.defects))
        for defect in self.defects:
            check_fits(defect, self.geometry)
        for key, unit in (("fs", "Hz"), ("duration", "s"), ("max_step", "s")):
            value = getattr(self, key)
            if not (value > 0 and math.isfinite(value)):
                raise ValueError(
                    f"simulation.{key} must be a finite number > 0 {unit}, got {value!r}"
                )
        if not 0 <= self.settle <= MAX_SETTLE:
            raise ValueError(
                f"simulation.settle must be in [0, {MAX_SETTLE:g}] s, got {self.settle!r}"
            )
        _check_finite("simulation.cage_angle0", self.cage_angle0, "rad")
        constant = self.hertz_constant
        if constant is not None and not (constant > 0 and math.isfinite(constant)):
            raise ValueError(
                f"bearing.hertz_constant must be a finite number > 0 N/m^1.5, got {constant!r}"
            )

    @property
    def contact_constant(self) -> float:
        """The load-deflection constant K of Q = K delta^1.5 used, N/m^1.5: `hertz_constant`,
        else the series combination of the inner and outer Hamrock-Brewe contacts
        (contact.combined_contact_constant)."""
        if self.hertz_constant is None:
            return combined_contact_constant(self.geometry)
        return self.hertz_constant
