"""Hertzian point contact between a ball and its raceways.

The load-deflection law of one ball-race contact is Q = K delta^1.5 (Q in N, delta in m,
K in N/m^1.5). K follows from the contact curvatures and the material with the closed-form
approximations of the elliptic integrals by Hamrock & Brewe, "Simplified solution for stresses
and deformations", J. Lubrication Technology 105 (1983) 171-177 (also Harris & Kotzalas,
*Rolling Bearing Analysis*, 5th ed., 2007, vol. 1, ch. 6):

    kappa = (R_y/R_x)^(2/pi)                       ellipticity ratio a/b
    E(kappa) ~ 1 + (pi/2 - 1) R_x/R_y              complete elliptic integral, 2nd kind
    F(kappa) ~ pi/2 + (pi/2 - 1) ln(R_y/R_x)       complete elliptic integral, 1st kind
    delta = F [ 9/(2 E R) (Q/(pi kappa E'))^2 ]^(1/3)
  => K = pi kappa E' sqrt(2 E R / (9 F^3))

with 1/R = 1/R_x + 1/R_y and E' = E/(1 - nu^2) (same material for ball and race).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from .geometry import BearingGeometry


@dataclass(frozen=True)
class ContactCurvature:
    """Effective radii of one ball-race contact, m: R_x along the rolling direction, R_y across
    it (in the groove)."""

    rx: float
    ry: float


def _gamma(geometry: BearingGeometry) -> float:
    return geometry.ball_diameter * math.cos(geometry.contact_angle) / geometry.pitch_diameter


def inner_contact_curvature(geometry: BearingGeometry) -> ContactCurvature:
    """Ball-inner race contact: convex race along the rolling direction, concave groove across
    (Harris & Kotzalas 2007, eqs. 2.27-2.30). Radii in m."""
    d = geometry.ball_diameter
    gamma = _gamma(geometry)
    return ContactCurvature(
        rx=1 / ((2 / d) / (1 - gamma)),
        ry=1 / (2 / d - 1 / (geometry.inner_groove_curvature * d)),
    )


def outer_contact_curvature(geometry: BearingGeometry) -> ContactCurvature:
    """Ball-outer race contact: concave race along the rolling direction and across
    (Harris & Kotzalas 2007, eqs. 2.31-2.34). Radii in m."""
    d = geometry.ball_diameter
    gamma = _gamma(geometry)
    return ContactCurvature(
        rx=1 / ((2 / d) / (1 + gamma)),
        ry=1 / (2 / d - 1 / (geometry.outer_groove_curvature * d)),
    )


def load_deflection_constant(
    curvature: ContactCurvature, youngs_modulus: float, poisson_ratio: float
) -> float:
    """Hertz load-deflection constant K (N/m^1.5) of one point contact, Hamrock & Brewe (1983)."""
    ratio = curvature.ry / curvature.rx
    kappa = ratio ** (2 / math.pi)
    elliptic_e = 1 + (math.pi / 2 - 1) / ratio
    elliptic_f = math.pi / 2 + (math.pi / 2 - 1) * math.log(ratio)
    effective_radius = 1 / (1 / curvature.rx + 1 / curvature.ry)
    reduced_modulus = youngs_modulus / (1 - poisson_ratio**2)
    return (
        math.pi
        * kappa
        * reduced_modulus
        * math.sqrt(2 * elliptic_e * effective_radius / (9 * elliptic_f**3))
    )


def inner_contact_constant(geometry: BearingGeometry) -> float:
    """K_i of the ball-inner race contact, N/m^1.5."""
    return load_deflection_constant(
        inner_contact_curvature(geometry), geometry.youngs_modulus, geometry.poisson_ratio
    )


def outer_contact_constant(geometry: BearingGeometry) -> float:
    """K_o of the ball-outer race contact, N/m^1.5."""
    return load_deflection_constant(
        outer_contact_curvature(geometry), geometry.youngs_modulus, geometry.poisson_ratio
    )


def combined_contact_constant(geometry: BearingGeometry) -> float:
    """Series combination of inner and outer contact, K = (K_i^(-2/3) + K_o^(-2/3))^(-3/2),
    N/m^1.5 (Harris & Kotzalas 2007, eq. 7.11): the two deflections add at equal ball load."""
    k_inner = inner_contact_constant(geometry)
    k_outer = outer_contact_constant(geometry)
    return (k_inner ** (-2 / 3) + k_outer ** (-2 / 3)) ** (-3 / 2)
