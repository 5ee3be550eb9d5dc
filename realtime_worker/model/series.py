"""Series hybrid (paper Fig. 1): the ICE drives only the generator MG1 (a genset); the
traction machine MG2 alone drives the wheels; both machines share the battery (Eqs. 11-14).

The same two mechanical degrees of freedom as the power split (model/two_shaft.py), here
uncoupled: the genset shaft (ICE + MG1 through ``generator_ratio``) and the vehicle (MG2
through ``traction_ratio``). Every joule from the fuel to the wheels goes through both
machines and their inverters; in exchange the ICE speed is free (speed shifting, as in the
power split) and the ICE never idles at the wheels' command.

Supervisory strategy (SeriesEcu), a choice by ``genset_thermostat_power_w``:

* **load following** (0, the default): the power split's strategy (model/power_split.py)
  with the ICE power covering MG2's electrical power at the driver's demand (its loss map)
  plus the auxiliaries, through the generator (GENERATOR_EFFICIENCY), plus the SOC control's
  charging power; electric driving below ``e_drive_power_max_w`` (with its hysteresis) and
  ``e_drive_speed_max_mps``, minimum on time ``ice_min_on_s``;
* **thermostat** (> 0): the ICE runs at that power on its optimal line, switched by the
  effective SOC with the hysteresis ``soc_load_increase_on`` (start below) ..
  ``soc_load_increase_off`` (stop above), at standstill too; it also runs (at the power
  needed) when the battery alone cannot carry the demand.

In both, the ICE runs on its optimal operating line (model/ice_lines.py), MG1 holds the
line's speed, and MG2 recuperates when braking.
"""

from __future__ import annotations

from realtime_worker.model import em as em_model
from realtime_worker.model.battery import Battery
from realtime_worker.model.gearbox_oil import GearboxOilSetup
from realtime_worker.model.hev_ecu import IceOnReason
from realtime_worker.model.ice import Ice
from realtime_worker.model.params import SeriesParams, StrategyParams, VehicleParams
from realtime_worker.model.power_split import PowerSplit, PowerSplitEcu
from realtime_worker.model.two_shaft import TwoShaftDynamics

# Engineering choices (not figures of a source):
GENERATOR_EFFICIENCY = 0.92  # MG1 + inverter near their best: ICE power per electric power
# the battery carries a thermostat genset's shortfall up to this share of its discharge limit
THERMOSTAT_BATTERY_SHARE = 0.8


def series_dynamics(p: SeriesParams, wheel_radius_m: float, j_ice: float, j_mg1: float,
                    j_mg2: float) -> TwoShaftDynamics:
    """The genset shaft (w_c = ICE speed, MG1 at generator_ratio x) and the vehicle (MG2 at
    traction_ratio / r x v), with no coupling term."""
    return TwoShaftDynamics(p.generator_ratio, 0.0, 1.0 / wheel_radius_m,
                            p.traction_ratio / wheel_radius_m, j_ice + p.shaft_inertia_kg_m2,
                            j_mg1, j_mg2, 0.0)


class SeriesEcu(PowerSplitEcu):
    """The power split's ECU with the series' ICE request (see the module text)."""

    __slots__ = ()

    def ice_request(self, v_mps: float, f_drive_dem_n: float, driving: bool, running: bool,
                    p_chg: float, soc_eff: float, bat: Battery) -> tuple[float, IceOnReason]:
        s = self.s
        o = self.out
        p_el = 0.0  # MG2's electrical power at the driver's demand
        if driving and f_drive_dem_n > 0.0:
            w2 = self.dyn.w_mg2(v_mps)
            t2 = min(f_drive_dem_n / self.dyn.k_mg2, em_model.torque_limit_nm(self.mg2, w2))
            p_el = em_model.electrical_power_w(self.mg2, t2, w2)
        p_need = (max(p_el, 0.0) + bat.p.aux_power_w) / GENERATOR_EFFICIENCY
        if s.genset_thermostat_power_w > 0.0:
            reasons = IceOnReason.NONE
            if o.ice_enable and running and self.on_time_s < s.ice_min_on_s:
                reasons |= IceOnReason.MIN_ON_TIME
            charge_below = s.soc_load_increase_off if o.ice_enable else s.soc_load_increase_on
            if soc_eff < charge_below:
                reasons |= IceOnReason.SOC_LOW
            battery_share = THERMOSTAT_BATTERY_SHARE * bat.discharge_limit_w()
            if p_need > battery_share:
                reasons |= IceOnReason.POWER
            return max(s.genset_thermostat_power_w, p_need - battery_share), reasons
        p_ice = p_need + p_chg
        return p_ice, self.load_following_reasons(p_ice, v_mps, driving, running, bat)


class Series(PowerSplit):
    """The series hybrid as the simulation sees it (``powertrain.Powertrain``)."""

    __slots__ = ()

    def __init__(self, vp: VehicleParams, ice: Ice, gearbox_oil: GearboxOilSetup | None
                 ) -> None:
        if vp.series is None or vp.em is None or vp.mg1 is None:
            raise ValueError(f"vehicle {vp.name!r}: a series hybrid needs series, em (MG2) "
                             "and mg1 sections")
        dyn = series_dynamics(vp.series, vp.body.wheel_radius_m, vp.ice.inertia_kg_m2,
                              vp.mg1.inertia_kg_m2, vp.em.inertia_kg_m2)
        super().__init__(vp, ice, gearbox_oil, dyn, 0.0)

    def make_ecu(self, s: StrategyParams, vp: VehicleParams, ring_share: float
                 ) -> PowerSplitEcu:
        return SeriesEcu(s, self.dyn, self.mg1, self.mg2, vp, ring_share)

    def limits(self, v_mps: float) -> tuple[float, float]:
        """MG2's torque within what the battery and the genset at its peak power can feed."""
        d = self.dyn
        bat = self.battery
        assert bat is not None
        w2 = d.w_mg2(v_mps)
        t2 = em_model.torque_limit_nm(self.mg2, w2)
        p_el = (bat.discharge_limit_w() - bat.p.aux_power_w
                + self.ecu.ice_p_max_w * GENERATOR_EFFICIENCY)
        if p_el <= 0.0:
            t2 = 0.0
        elif w2 > 1.0:
            t2 = min(t2, em_model.torque_for_electrical_power(self.mg2, p_el, w2))
        return t2 * d.k_mg2, d.m22_rot
