"""Localized defects as time-varying displacement excitation.

A defect lowers the contact of the ball that is over it by a displacement H (m), subtracted from
that ball's deflection (reference paper, eqs. 1-17; the time-varying displacement approach of
Patil et al., Int. J. Mech. Sci. 52 (2010) 1193). The largest drop a ball of radius r can make
into a defect of chord b on a raceway of radius R is limited by the defect depth h and by the
geometry of the ball bridging the gap:

    H_max = min(h, r - sqrt(r^2 - (b/2)^2) - s (R - sqrt(R^2 - (b/2)^2)))

with s = +1 on the concave outer raceway and s = -1 on the convex inner raceway.

Two entry/exit profiles are offered:
- ``rectangular``: H jumps to H_max on entry and back on exit (the reference paper);
- ``smoothed``: H follows the ball's path into the gap, the same geometric drop evaluated with
  the ball's distance e from the nearer edge in place of b/2, so H rises from 0 at the edge to
  H_max at the middle (no displacement step).

Angles follow the model's convention: measured from +x (horizontal) towards +y (up), so the load
zone centre under a downward load is at -pi/2 ("6 o'clock").
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ._jit import kernel
from .geometry import BearingGeometry

PROFILES = ("rectangular", "smoothed")

# Layout of one row of the packed defect table read by the numba kernel.
(
    KIND,
    COS_HALF_WIDTH,
    SIN_HALF_WIDTH,
    DEPTH,
    COS_POSITION,
    SIN_POSITION,
    PROFILE,
    BALL_INDEX,
    BALL_RADIUS,
    OUTER_RADIUS,
    INNER_RADIUS,
    POSITION,
) = range(12)
DEFECT_FIELDS = 12
OUTER_KIND, INNER_KIND, BALL_KIND = 0.0, 1.0, 2.0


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


def _check_profile(profile: str):
    if profile not in PROFILES:
        raise ValueError(f"profile must be one of {', '.join(PROFILES)}, got {profile!r}")


def _check_size(kind: str, name: str, value: float, geometry: BearingGeometry):
    if not value > 0:
        raise ValueError(f"{kind} defect {name} must be > 0 m, got {value!r}")
    if value >= geometry.ball_diameter:
        raise ValueError(
            f"{kind} defect {name} ({value!r} m) must be smaller than the ball diameter "
            f"({geometry.ball_diameter!r} m)"
        )


@dataclass(frozen=True)
class OuterRaceDefect:
    """A spall on the stationary outer race.

    width: chord b along the raceway, m; depth: h, m; angle: centre position, rad (default
    -pi/2, 6 o'clock, centre of the load zone); profile: 'rectangular' or 'smoothed'.
    """

    width: float
    depth: float
    angle: float = -math.pi / 2
    profile: str = "rectangular"

    def half_angle(self, geometry: BearingGeometry) -> float:
        """Half the angular extent of the defect seen from the bearing centre, rad."""
        return math.asin(self.width / (2 * geometry.outer_raceway_radius))

    def max_drop(self, geometry: BearingGeometry) -> float:
        """H_max of a ball over the defect, m."""
        return defect_drop(
            self.width / 2, geometry.ball_radius, geometry.outer_raceway_radius, True, self.depth
        )

    def pack(self, geometry: BearingGeometry) -> np.ndarray:
        _check_size("outer-race", "width", self.width, geometry)
        if not self.depth > 0:
            raise ValueError(f"outer-race defect depth must be > 0 m, got {self.depth!r}")
        _check_profile(self.profile)
        return _row(
            OUTER_KIND,
            self.half_angle(geometry),
            self.depth,
            self.angle,
            self.profile,
            -1,
            geometry,
        )


@dataclass(frozen=True)
class InnerRaceDefect:
    """A spall on the rotating inner race.

    width: chord b along the raceway, m; depth: h, m; angle: position at t = 0, rad (it turns
    with the shaft); profile: 'rectangular' or 'smoothed'.
    """

    width: float
    depth: float
    angle: float = -math.pi / 2
    profile: str = "rectangular"

    def half_angle(self, geometry: BearingGeometry) -> float:
        """Half the angular extent of the defect seen from the bearing centre, rad."""
        return math.asin(self.width / (2 * geometry.inner_raceway_radius))

    def max_drop(self, geometry: BearingGeometry) -> float:
        """H_max of a ball over the defect, m."""
        return defect_drop(
            self.width / 2, geometry.ball_radius, geometry.inner_raceway_radius, False, self.depth
        )

    def pack(self, geometry: BearingGeometry) -> np.ndarray:
        _check_size("inner-race", "width", self.width, geometry)
        if not self.depth > 0:
            raise ValueError(f"inner-race defect depth must be > 0 m, got {self.depth!r}")
        _check_profile(self.profile)
        return _row(
            INNER_KIND,
            self.half_angle(geometry),
            self.depth,
            self.angle,
            self.profile,
            -1,
            geometry,
        )


@dataclass(frozen=True)
class BallDefect:
    """A pit on one ball.

    diameter: pit diameter L, m; depth: pit depth, m; ball: index of the faulty ball (0-based);
    angle: angle of the pit on the ball at t = 0, rad, measured from the ball's contact with the
    outer race (pi = facing the inner race). The pit angle advances at the ball spin rate, so the
    pit meets the outer race near angle 0 and the inner race near pi: two impacts per ball
    revolution. profile: 'rectangular' or 'smoothed'.
    """

    diameter: float
    depth: float = 0.2e-3
    ball: int = 0
    angle: float = 0.0
    profile: str = "rectangular"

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

    def pack(self, geometry: BearingGeometry) -> np.ndarray:
        _check_size("ball", "diameter", self.diameter, geometry)
        if not self.depth > 0:
            raise ValueError(f"ball defect depth must be > 0 m, got {self.depth!r}")
        if not 0 <= self.ball < geometry.n_balls:
            raise ValueError(
                f"ball defect ball index must be in 0..{geometry.n_balls - 1}, got {self.ball!r}"
            )
        _check_profile(self.profile)
        return _row(
            BALL_KIND,
            self.half_angle(geometry),
            self.depth,
            self.angle,
            self.profile,
            self.ball,
            geometry,
        )


Defect = OuterRaceDefect | InnerRaceDefect | BallDefect


def _row(kind, half_angle, depth, position, profile, ball, geometry):
    row = np.zeros(DEFECT_FIELDS)
    row[KIND] = kind
    row[COS_HALF_WIDTH], row[SIN_HALF_WIDTH] = math.cos(half_angle), math.sin(half_angle)
    row[DEPTH] = depth
    row[COS_POSITION], row[SIN_POSITION] = math.cos(position), math.sin(position)
    row[POSITION] = position
    row[PROFILE] = PROFILES.index(profile)
    row[BALL_INDEX] = ball
    row[BALL_RADIUS] = geometry.ball_radius
    row[OUTER_RADIUS] = geometry.outer_raceway_radius
    row[INNER_RADIUS] = geometry.inner_raceway_radius
    return row


def pack_defects(defects, geometry: BearingGeometry) -> np.ndarray:
    """Defects -> float64 table [n, DEFECT_FIELDS] for the numba kernel (validates each)."""
    rows = [defect.pack(geometry) for defect in defects]
    return np.array(rows, dtype=np.float64).reshape(len(rows), DEFECT_FIELDS)
