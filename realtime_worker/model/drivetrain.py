"""Rigid-body solver of the driveline chain ICE -K0- EM -clutch(es)- vehicle (pure).

Three bodies, each with its own speed state:

* ICE crankshaft, ``w_ice`` [rad/s], inertia ``J_ice``;
* EM rotor plus gearbox input, ``w_em`` [rad/s], inertia ``J_em`` (for the conventional
  topology this is just the gearbox input and K0 is a rigid, always locked joint);
* the vehicle, ``v`` [m/s], mass ``lambda * m`` (Eq. 6 of the paper: lambda covers wheels,
  brakes and axle; the ICE and EM inertias are modelled explicitly and reflected through the
  gear ratio when the clutches are locked, so they are not counted twice).

Couplings join an *upper* body to a *lower* one: K0 (ICE over EM, ratio 1) and up to two
driving clutches (EM over vehicle, ``w_em = k * v`` with ``k = i_gear * i_axle / r_dyn``).
A coupling is locked (the torque is whatever the constraint needs, checked against the
capacity) or slipping (it transmits ``capacity * sign(slip)``). Locked couplings merge bodies
into groups that move together; the groups' accelerations are solved, then the torques of the
locked couplings are recovered and checked against capacity, unlocking where exceeded.

Integration is explicit Euler with every force held over the step. All work terms are then
computed with the mean speed of the step, which makes the discrete kinetic-energy change equal
to the sum of the work terms exactly: the energy balance of the whole model closes to rounding
error and any residual points to a bookkeeping bug, not to the integrator. When a slipping
coupling synchronises within a step it locks and the two sides are joined with momentum
conserved; the kinetic energy that this inelastic join removes is booked as clutch loss.

Static forces (rolling resistance, brakes, gearbox drag) only ever oppose motion: a vehicle at
rest stays at rest unless the drive force exceeds them, and it never creeps backwards (the model
is forward-only; the brake system holds the car on a grade, like an auto-hold function).
"""

from __future__ import annotations

import math

INF = math.inf
# A slip smaller than this is rounding of a just-released lock (speeds of a few hundred rad/s
# carry ~1e-13 of it): it keeps the friction direction the coupling already has.
SLIP_EPS_RAD_S = 1e-9


class Coupling:
    """A clutch (or rigid joint) between an upper and a lower body."""

    __slots__ = ("ratio", "capacity_nm", "locked", "torque_nm", "slip_rad_s", "slip_dir")

    def __init__(self, ratio: float, capacity_nm: float, locked: bool) -> None:
        self.ratio = ratio  # upper speed = ratio * lower speed when locked
        self.capacity_nm = capacity_nm
        self.locked = locked
        self.torque_nm = 0.0  # transmitted, upper -> lower, in upper-body units
        self.slip_rad_s = 0.0  # upper-side speed minus ratio * lower speed
        # direction of the friction torque while slipping; set from the required torque when
        # a locked coupling breaks away at zero slip
        self.slip_dir = 0.0

    def release(self, direction: float) -> None:
        """Unlock on purpose (an ECU opening a locked clutch to slip it): at zero slip the
        friction torque acts in ``direction`` (+1: the upper body drives the lower one) until
        the slip itself gives the sign, never in the stale direction of an earlier slip."""
        self.locked = False
        self.slip_dir = direction


class DrivetrainState:
    """Speeds and the per-step results of the solver (pre-allocated, reused each step)."""

    __slots__ = (
        "w_ice",
        "w_em",
        "v",
        "k0",
        "clutches",
        # results of the last step
        "a_mps2",
        "f_brake_applied_n",
        "f_roll_applied_n",
        "f_gbloss_applied_n",
        "t_ice_applied_nm",
        "join_loss_j",
        "slip_loss_w",
        "w_ice_mean",
        "w_em_mean",
        "v_mean",
        "_acc",
        "_ice_held",
    )

    def __init__(self, k0: Coupling, clutches: tuple[Coupling, ...]) -> None:
        self.w_ice = 0.0
        self.w_em = 0.0
        self.v = 0.0
        self.k0 = k0
        self.clutches = clutches
        self.a_mps2 = 0.0
        self.f_brake_applied_n = 0.0
        self.f_roll_applied_n = 0.0
        self.f_gbloss_applied_n = 0.0
        self.t_ice_applied_nm = 0.0
        self.join_loss_j = 0.0
        self.slip_loss_w = 0.0  # slip power of the couplings that slipped in the last step
        self.w_ice_mean = 0.0  # mean speeds of the last step, before any lock-up join
        self.w_em_mean = 0.0
        self.v_mean = 0.0
        self._acc = (0.0, 0.0, 0.0)
        self._ice_held = False  # this step brings the ICE exactly to rest (its drag holds it)


def _sgn(x: float) -> float:
    return 1.0 if x > 0.0 else (-1.0 if x < 0.0 else 0.0)


def step(
    s: DrivetrainState,
    dt_s: float,
    j_ice: float,
    j_em: float,
    m_veh: float,
    t_ice_nm: float,
    t_em_nm: float,
    f_dyn_n: float,
    f_roll_n: float,
    f_brake_n: float,
    f_gbloss_n: float,
    ice_free_can_stop: bool,
) -> None:
    """Advance the three speeds by one step.

    ``f_dyn_n`` are forces on the vehicle that keep their sign at rest (air drag, gradient);
    ``f_roll_n``, ``f_brake_n``, ``f_gbloss_n`` are magnitudes that oppose motion.
    ``ice_free_can_stop``: the ICE is unfuelled, so while K0 is open its friction may bring it
    to rest (but never turn it backwards).
    """
    k0 = s.k0
    cl = s.clutches
    # Capacity-exceeded locks are released and the system re-solved (a few passes at most).
    for _ in range(4):
        if _solve(s, dt_s, j_ice, j_em, m_veh, t_ice_nm, t_em_nm, f_dyn_n, f_roll_n, f_brake_n,
                  f_gbloss_n, ice_free_can_stop):
            break
    _integrate_and_join(s, dt_s, j_ice, j_em, m_veh, k0, cl)


def _solve(
    s: DrivetrainState,
    dt_s: float,
    j_ice: float,
    j_em: float,
    m_veh: float,
    t_ice: float,
    t_em: float,
    f_dyn: float,
    f_roll: float,
    f_brake: float,
    f_gbloss: float,
    ice_free_can_stop: bool,
) -> bool:
    """One solve; returns False when a locked coupling had to be released (solve again)."""
    k0 = s.k0
    cl = s.clutches
    locked_c: Coupling | None = None
    for c in cl:
        if c.locked:
            if locked_c is not None:  # two locked clutches over-constrain: keep the first
                c.locked = False
            else:
                locked_c = c
    # Slipping couplings transmit capacity * sign(slip); with zero slip, no torque yet.
    if not k0.locked:
        k0.slip_rad_s = s.w_ice - s.w_em
        if abs(k0.slip_rad_s) > SLIP_EPS_RAD_S:
            k0.slip_dir = _sgn(k0.slip_rad_s)
        k0.torque_nm = k0.capacity_nm * k0.slip_dir
    slip_on_em = 0.0  # torque leaving the EM body through slipping clutches
    slip_on_veh = 0.0  # force arriving at the vehicle through slipping clutches
    for c in cl:
        if not c.locked:
            c.slip_rad_s = s.w_em - c.ratio * s.v
            if abs(c.slip_rad_s) > SLIP_EPS_RAD_S:
                c.slip_dir = _sgn(c.slip_rad_s)
            c.torque_nm = c.capacity_nm * c.slip_dir
            slip_on_em += c.torque_nm
            slip_on_veh += c.torque_nm * c.ratio

    f_static = f_roll + f_brake + f_gbloss
    a_ice = t_ice  # external loads per body, slipping couplings included
    a_em = t_em - slip_on_em
    a_veh = f_dyn + slip_on_veh
    if not k0.locked:
        a_ice -= k0.torque_nm
        a_em += k0.torque_nm

    # Group containing the vehicle: reference coordinate = vehicle speed.
    if locked_c is not None:
        k = locked_c.ratio
        inertia = m_veh + j_em * k * k
        load = a_veh + a_em * k
        if k0.locked:
            inertia += j_ice * k * k
            load += a_ice * k
    else:
        inertia = m_veh
        load = a_veh
    acc_v, f_static_applied = _with_static_friction(s.v, dt_s, inertia, load, f_static)
    # Reduce the controllable brake first, then gearbox drag, then rolling resistance.
    rem = f_static_applied
    s.f_brake_applied_n = min(f_brake, rem)
    rem -= s.f_brake_applied_n
    s.f_gbloss_applied_n = min(f_gbloss, rem)
    rem -= s.f_gbloss_applied_n
    s.f_roll_applied_n = rem

    if locked_c is not None:
        acc_em = locked_c.ratio * acc_v
        acc_ice = acc_em if k0.locked else 0.0
        if not k0.locked:
            acc_ice = a_ice / j_ice
    else:
        if k0.locked:
            acc_em = (a_em + a_ice) / (j_em + j_ice)
            acc_ice = acc_em
        else:
            acc_em = a_em / j_em
            acc_ice = a_ice / j_ice

    # The ICE alone (K0 open) is held at rest by its friction, never turned backwards; so is
    # the ICE locked to a free input shaft (every driving clutch open) when nothing but its
    # own drag would turn the two backwards.
    t_ice_applied = t_ice
    held = False
    if ice_free_can_stop and s.w_ice + acc_ice * dt_s < 0.0:
        if not k0.locked:
            held = True
            acc_ice = -s.w_ice / dt_s
            t_ice_applied = j_ice * acc_ice + k0.torque_nm
        elif locked_c is None and a_em >= 0.0:
            held = True
            acc_ice = -s.w_ice / dt_s
            acc_em = acc_ice
            t_ice_applied = (j_ice + j_em) * acc_ice - a_em
    s._ice_held = held
    s.t_ice_applied_nm = t_ice_applied

    ok = True
    if k0.locked:
        k0.torque_nm = t_ice_applied - j_ice * acc_ice
        k0.slip_rad_s = 0.0
        if abs(k0.torque_nm) > k0.capacity_nm:
            k0.locked = False
            k0.slip_dir = _sgn(k0.torque_nm)
            ok = False
    if locked_c is not None:
        t_k0 = k0.torque_nm
        locked_c.torque_nm = t_em + t_k0 - slip_on_em - j_em * acc_em
        locked_c.slip_rad_s = 0.0
        if abs(locked_c.torque_nm) > locked_c.capacity_nm:
            locked_c.locked = False
            locked_c.slip_dir = _sgn(locked_c.torque_nm)
            ok = False
    s._acc = (acc_ice, acc_em, acc_v)
    return ok


def _with_static_friction(
    v: float, dt_s: float, inertia: float, load: float, f_static: float
) -> tuple[float, float]:
    """Acceleration of the vehicle group and the static force actually applied."""
    if v <= 0.0:
        if load <= f_static:  # held: brakes/rolling resistance (or hill hold) keep it at rest
            return 0.0, max(load, 0.0)
        return (load - f_static) / inertia, f_static
    acc = (load - f_static) / inertia
    if v + acc * dt_s < 0.0:  # would reverse within the step: stop exactly at zero
        acc = -v / dt_s
        return acc, load - inertia * acc
    return acc, f_static


def _integrate_and_join(
    s: DrivetrainState,
    dt_s: float,
    j_ice: float,
    j_em: float,
    m_veh: float,
    k0: Coupling,
    cl: tuple[Coupling, ...],
) -> None:
    acc_ice, acc_em, acc_v = s._acc
    s.a_mps2 = acc_v
    w_ice0 = s.w_ice
    w_em0 = s.w_em
    v0 = s.v
    s.w_ice += acc_ice * dt_s
    s.w_em += acc_em * dt_s
    s.v += acc_v * dt_s
    if s._ice_held:  # exactly at rest, not a rounding error below it
        s.w_ice = 0.0
        if k0.locked:
            s.w_em = 0.0
    if s.v < 0.0:
        s.v = 0.0
    locked_c = None
    for c in cl:
        if c.locked:
            locked_c = c
    if locked_c is not None:  # keep the constraint exact (no drift from rounding)
        s.w_em = locked_c.ratio * s.v
    if k0.locked:
        s.w_ice = s.w_em
    s.w_ice_mean = 0.5 * (w_ice0 + s.w_ice)
    s.w_em_mean = 0.5 * (w_em0 + s.w_em)
    s.v_mean = 0.5 * (v0 + s.v)
    # slip power of this step, from the couplings that slipped in it (before any lock-up
    # below: a coupling that locks at the end of the step still slipped during it)
    slip_w = 0.0
    if not k0.locked:
        slip_w += k0.torque_nm * (s.w_ice_mean - s.w_em_mean)
    for c in cl:
        if not c.locked:
            slip_w += c.torque_nm * (s.w_em_mean - c.ratio * s.v_mean)
    s.slip_loss_w = slip_w
    s.join_loss_j = 0.0
    # Lock-up: a slipping coupling whose slip changed sign (or vanished) within the step.
    if not k0.locked and k0.capacity_nm > 0.0:
        new_slip = s.w_ice - s.w_em
        if new_slip == 0.0 or (new_slip > 0.0) != (k0.slip_dir > 0.0):
            ke0 = _kinetic(s, j_ice, j_em, m_veh)
            i_ice = j_ice
            if locked_c is not None:
                k = locked_c.ratio
                i_em = j_em + m_veh / (k * k)
            else:
                i_em = j_em
            w = (i_ice * s.w_ice + i_em * s.w_em) / (i_ice + i_em)
            s.w_ice = w
            s.w_em = w
            if locked_c is not None:
                s.v = w / locked_c.ratio
            k0.locked = True
            s.join_loss_j += ke0 - _kinetic(s, j_ice, j_em, m_veh)
    if locked_c is None:
        for c in cl:
            if c.capacity_nm <= 0.0:
                continue
            new_slip = s.w_em - c.ratio * s.v
            if new_slip == 0.0 or (new_slip > 0.0) != (c.slip_dir > 0.0):
                ke0 = _kinetic(s, j_ice, j_em, m_veh)
                i_up = j_em + (j_ice if k0.locked else 0.0)
                i_low = m_veh / (c.ratio * c.ratio)
                w = (i_up * s.w_em + i_low * c.ratio * s.v) / (i_up + i_low)
                if w < 0.0:
                    w = 0.0
                s.w_em = w
                if k0.locked:
                    s.w_ice = w
                s.v = w / c.ratio
                c.locked = True
                s.join_loss_j += ke0 - _kinetic(s, j_ice, j_em, m_veh)
                break


def _kinetic(s: DrivetrainState, j_ice: float, j_em: float, m_veh: float) -> float:
    return 0.5 * (j_ice * s.w_ice * s.w_ice + j_em * s.w_em * s.w_em + m_veh * s.v * s.v)
