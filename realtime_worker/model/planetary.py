"""Planetary gear set of an input power split (pure): kinematics, statics, dynamics.

Sun (MG1), carrier (ICE), ring (MG2 through its reduction, and the axle). With the stationary
ratio rho = z_sun / z_ring the Willis equation is

    w_sun * rho + w_ring = (1 + rho) * w_carrier,  i.e.  w_sun = a * w_carrier - b * w_ring,
    a = (1 + rho) / rho,  b = 1 / rho.

With ideal (lossless, massless) gears the carrier torque divides in fixed shares: the sun
takes rho / (1 + rho) of it and the ring 1 / (1 + rho), whatever the speeds (torque balance);
the power balance T_c w_c = T_s w_s + T_r w_r then follows from Willis. This is what lets a
power split choose the ICE speed freely (MG1 sets it) while the ring carries a fixed share of
the ICE torque to the wheels (speed shifting, paper Fig. 5).

Dynamics in the two free coordinates (w_carrier, v) with w_ring = k_r v (k_r = final drive /
wheel radius) and w_mg2 = g2 w_ring: model/two_shaft.py (shared with the series hybrid).
"""

from __future__ import annotations

from realtime_worker.model.params import PlanetaryParams
from realtime_worker.model.two_shaft import TwoShaftDynamics


def stationary_ratio(p: PlanetaryParams) -> float:
    return p.z_sun / p.z_ring


def willis_coefficients(p: PlanetaryParams) -> tuple[float, float]:
    """(a, b) of w_sun = a w_carrier - b w_ring."""
    rho = stationary_ratio(p)
    return (1.0 + rho) / rho, 1.0 / rho


def sun_speed(p: PlanetaryParams, w_carrier: float, w_ring: float) -> float:
    a, b = willis_coefficients(p)
    return a * w_carrier - b * w_ring


def carrier_speed(p: PlanetaryParams, w_sun: float, w_ring: float) -> float:
    rho = stationary_ratio(p)
    return (rho * w_sun + w_ring) / (1.0 + rho)


def torque_shares(p: PlanetaryParams) -> tuple[float, float]:
    """(sun, ring) share of the carrier torque in the ideal gear set."""
    rho = stationary_ratio(p)
    return rho / (1.0 + rho), 1.0 / (1.0 + rho)


class SplitDynamics(TwoShaftDynamics):
    """The power split's dynamics (model/two_shaft.py): w_carrier = w_c, the sun is MG1, the
    ring turns at final_drive / r v and MG2 at mg2_ratio times the ring."""

    __slots__ = ()

    def __init__(self, p: PlanetaryParams, wheel_radius_m: float, j_ice: float, j_mg1: float,
                 j_mg2: float) -> None:
        a, b = willis_coefficients(p)
        k_ring = p.final_drive / wheel_radius_m  # w_ring per v
        super().__init__(a, b, k_ring, p.mg2_ratio * k_ring, j_ice + p.carrier_inertia_kg_m2,
                         j_mg1, j_mg2, p.ring_inertia_kg_m2)
