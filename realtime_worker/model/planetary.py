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
wheel radius) and w_mg2 = g2 w_ring: the kinetic energy 1/2 q^T M q gives the constant mass
matrix below; generalized forces are the torques times the partial speeds. Explicit Euler with
the work of each step taken at the mean speeds closes the energy balance exactly (as the
clutched driveline does).
"""

from __future__ import annotations

from realtime_worker.model.params import PlanetaryParams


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


class SplitDynamics:
    """Mass matrix of the power split in (w_carrier [rad/s], v [m/s]) and the speeds of the
    other members from them."""

    __slots__ = ("a", "b", "k_ring", "k_mg2", "m11", "m12", "m22_rot")

    def __init__(self, p: PlanetaryParams, wheel_radius_m: float, j_ice: float, j_mg1: float,
                 j_mg2: float) -> None:
        a, b = willis_coefficients(p)
        self.a = a
        self.b = b
        self.k_ring = p.final_drive / wheel_radius_m  # w_ring per v
        self.k_mg2 = p.mg2_ratio * self.k_ring  # w_mg2 per v
        kb = b * self.k_ring  # w_sun = a w_c - kb v
        self.m11 = j_ice + p.carrier_inertia_kg_m2 + a * a * j_mg1
        self.m12 = -a * kb * j_mg1
        # rotating parts reflected to the vehicle (the vehicle's own lambda m is added on top)
        self.m22_rot = (kb * kb * j_mg1 + self.k_mg2 * self.k_mg2 * j_mg2
                        + self.k_ring * self.k_ring * p.ring_inertia_kg_m2)

    def w_sun(self, w_carrier: float, v_mps: float) -> float:
        return self.a * w_carrier - self.b * self.k_ring * v_mps

    def w_mg2(self, v_mps: float) -> float:
        return self.k_mg2 * v_mps

    def forces(self, t_ice_nm: float, t_mg1_nm: float, t_mg2_nm: float) -> tuple[float, float]:
        """Generalized forces of the machine torques on (w_carrier, v)."""
        return (t_ice_nm + self.a * t_mg1_nm,
                -self.b * self.k_ring * t_mg1_nm + self.k_mg2 * t_mg2_nm)

    def kinetic_j(self, w_carrier: float, v_mps: float, m_veh_kg: float) -> float:
        m22 = m_veh_kg + self.m22_rot
        return 0.5 * (self.m11 * w_carrier * w_carrier + 2.0 * self.m12 * w_carrier * v_mps
                      + m22 * v_mps * v_mps)
