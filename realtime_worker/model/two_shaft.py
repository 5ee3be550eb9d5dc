"""Two mechanical degrees of freedom of the electrically coupled hybrids (pure): the ICE
shaft's speed w_c and the vehicle speed v.

The power split (model/planetary.py) and the series hybrid (model/series.py) both have a
generator MG1 whose speed is w_mg1 = a w_c - kb v and a traction machine MG2 at
w_mg2 = k_mg2 v; the axle carries k_ring v. In the power split (a, kb) come from the Willis
equation and the shafts are coupled (m12 != 0); in the series, MG1 is geared to the ICE only
(kb = 0, m12 = 0) and nothing but MG2 drives the wheels.

The kinetic energy 1/2 q^T M q of q = (w_c, v) gives the constant mass matrix (m11, m12,
m22_rot + the vehicle's own lambda m); generalized forces are each torque times its partial
speed. Explicit Euler with the work of each step taken at the mean speeds closes the energy
balance exactly (as the clutched driveline does).
"""

from __future__ import annotations


class TwoShaftDynamics:
    """Mass matrix in (w_c [rad/s], v [m/s]) and the machines' speeds from them.

    ``a``, ``b``, ``k_ring``: w_mg1 = a w_c - b k_ring v; ``k_mg2``: w_mg2 = k_mg2 v;
    ``j_c``: inertia on the ICE shaft besides MG1's (ICE, carrier, gears);
    ``j_ring``: inertia turning at k_ring v (ring, counter gear)."""

    __slots__ = ("a", "b", "k_ring", "k_mg2", "m11", "m12", "m22_rot")

    def __init__(self, a: float, b: float, k_ring: float, k_mg2: float, j_c: float,
                 j_mg1: float, j_mg2: float, j_ring: float) -> None:
        self.a = a
        self.b = b
        self.k_ring = k_ring
        self.k_mg2 = k_mg2
        kb = b * k_ring
        self.m11 = j_c + a * a * j_mg1
        self.m12 = -a * kb * j_mg1
        # rotating parts reflected to the vehicle (the vehicle's own lambda m is added on top)
        self.m22_rot = kb * kb * j_mg1 + k_mg2 * k_mg2 * j_mg2 + k_ring * k_ring * j_ring

    def w_sun(self, w_carrier: float, v_mps: float) -> float:
        """MG1's speed (the sun of a power split)."""
        return self.a * w_carrier - self.b * self.k_ring * v_mps

    def w_mg2(self, v_mps: float) -> float:
        return self.k_mg2 * v_mps

    def forces(self, t_ice_nm: float, t_mg1_nm: float, t_mg2_nm: float) -> tuple[float, float]:
        """Generalized forces of the machine torques on (w_c, v)."""
        return (t_ice_nm + self.a * t_mg1_nm,
                -self.b * self.k_ring * t_mg1_nm + self.k_mg2 * t_mg2_nm)

    def kinetic_j(self, w_carrier: float, v_mps: float, m_veh_kg: float) -> float:
        m22 = m_veh_kg + self.m22_rot
        return 0.5 * (self.m11 * w_carrier * w_carrier + 2.0 * self.m12 * w_carrier * v_mps
                      + m22 * v_mps * v_mps)
