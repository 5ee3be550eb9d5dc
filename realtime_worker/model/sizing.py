"""Degree of hybridisation: the machines' peak powers and the scaling that sets a DoH (pure).

DoH = P_EM / (P_EM + P_ICE), the share of electric power in the installed peak power, with
P_EM the EM's peak mechanical power (max over speed of its torque limit x speed) and P_ICE the
ICE's (max of full load x speed). A vehicle file's ``hybridisation`` section asks for a DoH;
the components are scaled linearly from the vehicle's own maps (the usual first-order sizing
of design studies, e.g. FASTSim's power-based scaling of its components):

* EM by ``s_em = P_EM,target / P_EM``: torque limit x s_em at every speed (same base and
  maximum speed); the efficiency maps keep their value at the same *relative* torque, i.e.
  eta_scaled(w, T) = eta(w, T / s_em); rotor inertia x s_em.
* the HEV strategy's power thresholds with the EM (electric-driving power limit and its
  hysteresis, the load-increase power limit): they say how much of the drive the EM takes,
  so a smaller EM gets a lower limit; the torque figures (start reserve, minimum
  load-increase torque) are what the ICE start and charging need and stay;
* battery with the EM (``battery: scale``): nominal energy and both power limits x s_em, so
  the C-rate the EM asks of it and the electric range per EM power stay the same;
  ``battery: keep`` leaves it as it is.
* ICE, when the total is kept (``keep: total_power``): ``s_ice = (1 - DoH) x P_total / P_ICE``
  on full load, friction, fuel-rate torque axis and fuel rate (the same BSFC at the same
  relative load, a Willans-line scaling), displacement and crank inertia; with ``keep:
  ice_power`` the ICE is unchanged and P_EM,target = DoH / (1 - DoH) x P_ICE.
"""

from __future__ import annotations

from dataclasses import replace
from enum import Enum

from realtime_worker.model.maps import Table1D, Table2D
from realtime_worker.model.params import BatteryParams, EmParams, IceParams, StrategyParams


class KeepPower(Enum):
    ICE_POWER = "ice_power"  # the ICE stays; the EM (and battery) are sized for the DoH
    TOTAL_POWER = "total_power"  # P_EM + P_ICE stays; the ICE shrinks as the EM grows


def peak_power_w(torque_by_speed: Table1D, max_speed_rad_s: float) -> float:
    """Largest torque x speed of a speed -> torque table up to ``max_speed_rad_s`` (at its
    breakpoints and at the maximum speed: the product of linear pieces peaks at one of them
    or in between, which the breakpoint grid of these maps resolves to well under 1 %)."""
    speeds = [w for w in torque_by_speed.x if 0.0 < w <= max_speed_rad_s] + [max_speed_rad_s]
    return max(torque_by_speed(w) * w for w in speeds)


def em_power_w(em: EmParams) -> float:
    return peak_power_w(em.torque_limit, em.max_speed_rad_s)


def ice_power_w(ice: IceParams) -> float:
    return peak_power_w(ice.full_load, ice.max_speed_rad_s)


def degree_of_hybridisation(em: EmParams, ice: IceParams) -> float:
    p_em = em_power_w(em)
    return p_em / (p_em + ice_power_w(ice))


def _scale_values(t: Table1D, s: float) -> Table1D:
    return Table1D(t.name, t.x, [v * s for v in t.y], t.extrapolation)


def _scale_torque_axis(t: Table2D, s: float, value_scale: float = 1.0) -> Table2D:
    """z(x, y) -> value_scale x z(x, y / s): the y axis (torque) stretched by s."""
    return Table2D(t.name, t.x, [y * s for y in t.y],
                   [[v * value_scale for v in row] for row in t.z], t.extrapolation)


def scale_em(em: EmParams, s: float, speed: float = 1.0) -> EmParams:
    """Torque x ``s`` (inertia with it) and, for a machine of another speed range, speed x
    ``speed`` (peak power x s x speed): efficiency kept at the same relative speed and torque."""
    def axes(t: Table2D) -> Table2D:
        return Table2D(t.name, [w * speed for w in t.x], [y * s for y in t.y], t.z,
                       t.extrapolation)

    tl = em.torque_limit
    return replace(em, inertia_kg_m2=em.inertia_kg_m2 * s,
                   torque_limit=Table1D(tl.name, [w * speed for w in tl.x],
                                        [v * s for v in tl.y], tl.extrapolation),
                   eff_motor=axes(em.eff_motor), eff_generator=axes(em.eff_generator),
                   max_speed_rad_s=em.max_speed_rad_s * speed)


def scale_battery(bat: BatteryParams, s: float) -> BatteryParams:
    return replace(bat, energy_nom_j=bat.energy_nom_j * s,
                   charge_power_limit=_scale_values(bat.charge_power_limit, s),
                   discharge_power_limit=_scale_values(bat.discharge_power_limit, s))


def scale_ice(ice: IceParams, s: float) -> IceParams:
    return replace(ice, displacement_m3=ice.displacement_m3 * s,
                   inertia_kg_m2=ice.inertia_kg_m2 * s,
                   full_load=_scale_values(ice.full_load, s),
                   friction=_scale_values(ice.friction, s),
                   fuel_rate=_scale_torque_axis(ice.fuel_rate, s, s))


def scale_strategy(st: StrategyParams, s: float) -> StrategyParams:
    return replace(st, e_drive_power_max_w=st.e_drive_power_max_w * s,
                   e_drive_hysteresis_w=st.e_drive_hysteresis_w * s,
                   load_increase_power_max_w=st.load_increase_power_max_w * s)


def hybridise(em: EmParams, bat: BatteryParams, ice: IceParams, st: StrategyParams, doh: float,
              keep: KeepPower, scale_battery_with_em: bool
              ) -> tuple[EmParams, BatteryParams, IceParams, StrategyParams]:
    """EM, battery, ICE and strategy scaled to the degree of hybridisation ``doh``
    (0 < doh < 1)."""
    if not 0.0 < doh < 1.0:
        raise ValueError(f"degree of hybridisation must be within (0, 1), got {doh}")
    p_em = em_power_w(em)
    p_ice = ice_power_w(ice)
    if keep is KeepPower.TOTAL_POWER:
        total = p_em + p_ice
        p_em_target = doh * total
        ice = scale_ice(ice, (1.0 - doh) * total / p_ice)
    else:
        p_em_target = doh / (1.0 - doh) * p_ice
    s_em = p_em_target / p_em
    if scale_battery_with_em:
        bat = scale_battery(bat, s_em)
    return scale_em(em, s_em), bat, ice, scale_strategy(st, s_em)
