"""Localized defects as time-varying displacement excitation.

A defect lowers the contact of the ball that is over it by a displacement H (m), subtracted from
that ball's deflection (reference paper, eqs. 1-17; the time-varying displacement approach of
Patil et al., Int. J. Mech. Sci. 52 (2010) 1193). The largest drop a ball of radius r can make
into a defect of chord b on a raceway of radius R is limited by the defect depth h and by the
geometry of the ball bridging the gap:

    H_max = min(h, r - sqrt(r^2 - (b/2)^2) - s (R - sqrt(R^2 - (b/2)^2)))

with s = +1 on the concave outer raceway and s = -1 on the convex inner raceway.

Three entry/exit profiles are offered:
- ``rectangular``: H jumps to H_max on entry and back on exit (the reference paper);
- ``smoothed``: H follows the ball's path into the gap, the same geometric drop evaluated with
  the ball's distance e from the nearer edge in place of b/2, so H rises from 0 at the edge to
  H_max at the middle (no displacement step);
- ``restressing``: the smoothed path from the leading edge (the one the ball meets first) to
  the middle, then H_max until the trailing edge, where H returns to 0 at once. Singh, Kopke,
  Howard & Petersen (JSV 333 (2014) 5356, "Analyses of contact forces and vibration response
  for a defective rolling element bearing as an aid to determine the defect size") found the
  rolling element de-stresses gradually as it rolls into a line spall (a low-frequency entry
  event) and is re-stressed abruptly where it strikes the exit edge (the high-frequency
  impact). Which edge leads follows the relative motion (`datagen.model.pack`): a ball rolls
  over an outer-race spall at the cage rate (towards increasing angle), over an inner-race
  spall at cage - shaft rate (towards decreasing angle), and a ball pit passes its contacts at
  the spin rate.

Angles follow the model's convention: measured from +x (horizontal) towards +y (up), so the load
zone centre under a downward load is at -pi/2 ("6 o'clock").

Each defect validates itself when it is made; `check_fits` checks it against a bearing (the
simulation spec, datagen/spec.py, does so for its defects). The kernel reads them packed into a
table by `datagen.model.pack`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from typing import ClassVar

from ._jit import kernel
from .faults import SIZE_KEYS
from .geometry import BearingGeometry

PROFILES = ("rectangular", "smoothed", "restressing")
"""The entry/exit profiles of a defect (module docstring), in the order of their codes in the
kernel's defect table."""
DEFECT_ORDER = ("outer", "inner", "ball")
"""The order of the defects of a spec, whatever the order of a class's kinds: the kernel sums
the defects' drops in order, and with three of them the order can change the last bit."""


def clock_to_angle(clock: float) -> float:
    """Clock position (12 = top, 3 = +x, 6 = bottom) -> model angle, rad."""
    return math.pi / 2 - clock * math.pi / 6


@kernel
def defect_drop(half_chord, ball_radius, race_radius, concave, depth):
    """Depth (m) by which a ball of radius `ball_radius` (m) sinks into a gap of half chord
    `half_chord` (m) on a race of radius `race_radius` (m) (concave: the outer race), capped at
    the defect depth `depth` (m). Compiled: the kernel evaluates it inside the defect zone."""
    ball_sag = ball_radius - math.sqrt(ball_radius * ball_radius - half_chord * half_chord)
    race_sag = race_radius - math.sqrt(race_radius * race_radius - half_chord * half_chord)
    return min(depth, ball_sag - race_sag if concave else ball_sag + race_sag)


def check_profile(profile: str, key: str) -> None:
    """Raise ValueError unless `profile` (the value of config key `key`) is one of PROFILES."""
    if profile not in PROFILES:
        raise ValueError(f"{key} must be one of {', '.join(PROFILES)}, got {profile!r}")


def _check(defect: Defect) -> None:
    """The checks every defect passes on its own: size (m) and depth (m) > 0, a finite angle
    (rad), a known profile; messages name the [defects.KIND] config key."""
    section = f"defects.{defect.kind}"
    size_key = SIZE_KEYS[defect.kind]
    size = getattr(defect, size_key)
    if not size > 0:
        raise ValueError(f"{section}.{size_key} must be > 0 m, got {size!r}")
    if not defect.depth > 0:
        raise ValueError(f"{section}.depth must be > 0 m, got {defect.depth!r}")
    if not math.isfinite(defect.angle):
        raise ValueError(f"{section}: the defect angle must be finite, got {defect.angle!r}")
    check_profile(defect.profile, f"{section}.profile")


def check_fits(defect: Defect, geometry: BearingGeometry) -> None:
    """Raise ValueError unless `defect` fits the bearing `geometry`: its size (m) below the ball
    diameter, a pit's ball one of the bearing's balls."""
    size_key = SIZE_KEYS[defect.kind]
    size = getattr(defect, size_key)
    if not size < geometry.ball_diameter:
        raise ValueError(
            f"defects.{defect.kind}.{size_key} ({size!r} m) must be smaller than the ball "
            f"diameter ({geometry.ball_diameter!r} m)"
        )
    if isinstance(defect, BallDefect) and not defect.ball < geometry.n_balls:
        raise ValueError(
            f"defects.ball.ball must be in 0..{geometry.n_balls - 1} (the bearing's balls), "
            f"got {defect.ball!r}"
        )


@dataclass(frozen=True)
class _RaceDefect:
    """A spall on a raceway: the fields, checks, angular extent and drop that the outer- and
    inner-race defects share (`OuterRaceDefect`, `InnerRaceDefect`)."""

    width: float
    depth: float
    angle: float = -math.pi / 2
    profile: str = "rectangular"
    kind: ClassVar[str]
    concave: ClassVar[bool]
    """The raceway is concave (the outer race) or convex (the inner race)."""

    def __post_init__(self):
        _check(self)

    def raceway_radius(self, geometry: BearingGeometry) -> float:
        """Radius of the defect's raceway, m."""
        return geometry.outer_raceway_radius if self.concave else geometry.inner_raceway_radius

    def half_angle(self, geometry: BearingGeometry) -> float:
        """Half the angular extent of the defect seen from the bearing centre, rad."""
        return math.asin(self.width / (2 * self.raceway_radius(geometry)))

    def max_drop(self, geometry: BearingGeometry) -> float:
        """H_max of a ball over the defect, m."""
        return defect_drop(
            self.width / 2,
            geometry.ball_radius,
            self.raceway_radius(geometry),
            self.concave,
            self.depth,
        )

    def beside(self, width: float, depth: float, gap: float, geometry: BearingGeometry):
        """A further pit of this race's damage: chord `width` (m), depth `depth` (m), its edge
        `gap` m (a chord, >= 0) past this one's towards increasing angle, same profile. Real
        spalls come as clusters of pits along the track (Lessmeier et al. 2016; docs/physics.md);
        pits that do not overlap keep the kernel's sum of drops one drop per pit."""
        if not gap >= 0:
            raise ValueError(f"the gap between two pits must be >= 0 m, got {gap!r}")
        pit = replace(self, width=width, depth=depth)
        radius = self.raceway_radius(geometry)
        gap_angle = 2 * math.asin(gap / (2 * radius))
        angle = self.angle + self.half_angle(geometry) + gap_angle + pit.half_angle(geometry)
        return replace(pit, angle=angle)


@dataclass(frozen=True)
class OuterRaceDefect(_RaceDefect):
    """A spall on the stationary outer race: every ball that passes drops into it (BPFO).

    Parameters
    ----------
    width : float
        Chord b of the spall along the raceway, m.
    depth : float
        Depth h, m (the drop is the smaller of h and the ball's geometric sag into the chord).
    angle : float
        Centre position, rad from +x towards +y (default -pi/2: 6 o'clock, the centre of the
        load zone; `clock_to_angle` converts a clock position).
    profile : str
        ``"rectangular"`` (the drop jumps at the edges), ``"smoothed"`` (it follows the
        ball's path into the gap) or ``"restressing"`` (the smoothed path in, a jump out at
        the trailing edge; Singh et al. 2014, module docstring).

    Raises
    ------
    ValueError
        For a size <= 0, a value that is not finite or an unknown profile.

    References
    ----------
    .. [1] The reference paper, [1] of docs/physics.md (Shock and Vibration 2020,
       article 8861899): eqs. 1-17.
    .. [2] Patil et al., Int. J. Mech. Sci. 52 (2010) 1193: the time-varying displacement
       approach.
    .. [3] S. Singh, U. G. Kopke, C. Q. Howard, D. Petersen, J. Sound Vib. 333 (2014)
       5356-5377: the gradual entry and the abrupt re-stressing exit (``restressing``).
    """

    kind: ClassVar[str] = "outer"
    concave: ClassVar[bool] = True


@dataclass(frozen=True)
class InnerRaceDefect(_RaceDefect):
    """A spall on the rotating inner race: it turns with the shaft and meets the balls at BPFI.

    Parameters
    ----------
    width : float
        Chord b of the spall along the raceway, m.
    depth : float
        Depth h, m.
    angle : float
        Position at t = 0, rad from +x towards +y (it turns with the shaft).
    profile : str
        ``"rectangular"``, ``"smoothed"`` or ``"restressing"``, as for `OuterRaceDefect`.

    Raises
    ------
    ValueError
        For a size <= 0, a value that is not finite or an unknown profile.

    References
    ----------
    Those of `OuterRaceDefect`.
    """

    kind: ClassVar[str] = "inner"
    concave: ClassVar[bool] = False


@dataclass(frozen=True)
class BallDefect:
    """A pit on one ball: it strikes the outer and the inner race once each per ball turn
    (2 BSF).

    Parameters
    ----------
    diameter : float
        Pit diameter L, m.
    depth : float
        Pit depth, m.
    ball : int
        Index of the faulty ball (0-based).
    angle : float
        Angle of the pit on the ball at t = 0, rad, from the ball's contact with the outer race
        (pi: facing the inner race). It advances at the ball spin rate, so the pit meets the
        outer race near 0 and the inner race near pi.
    profile : str
        ``"rectangular"``, ``"smoothed"`` or ``"restressing"``, as for `OuterRaceDefect`.

    Raises
    ------
    ValueError
        For a size <= 0, a value that is not finite, a ball index < 0 or an unknown profile.

    References
    ----------
    .. [1] The reference paper, [1] of docs/physics.md (Shock and Vibration 2020,
       article 8861899): eqs. 1-17 (with an outer-race spall: the compound fault).
    """

    diameter: float
    depth: float = 0.2e-3
    ball: int = 0
    angle: float = 0.0
    profile: str = "rectangular"
    kind: ClassVar[str] = "ball"

    def __post_init__(self):
        _check(self)
        if not (int(self.ball) == self.ball and self.ball >= 0):
            raise ValueError(f"defects.ball.ball must be an index >= 0, got {self.ball!r}")

    def half_angle(self, geometry: BearingGeometry) -> float:
        """Half the angular extent of the pit seen from the ball centre, rad."""
        return math.asin(self.diameter / geometry.ball_diameter)

    def max_drop(self, geometry: BearingGeometry) -> tuple[float, float]:
        """H_max against the outer and the inner race, m."""
        r = geometry.ball_radius
        half = self.diameter / 2
        return (
            defect_drop(half, r, geometry.outer_raceway_radius, True, self.depth),
            defect_drop(half, r, geometry.inner_raceway_radius, False, self.depth),
        )


Defect = OuterRaceDefect | InnerRaceDefect | BallDefect
"""Any defect; `kind` is its name in the fault vocabulary (datagen/faults.py)."""
