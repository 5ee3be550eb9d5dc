"""The ECMS's equivalent fuel (pure): what the HEV-ECU's ``energy_management: ecms`` compares.

Equivalent fuel rate = ICE fuel + s P_bat / LHV, with P_bat the battery's own power (Eqs.
11-12) and the adaptive equivalence factor s = ecms_equivalence_factor + ecms_soc_gain
(soc_target - soc_eff) on the effective SOC (the adaptive ECMS of Sciarretta and Guzzella,
"Control of hybrid electric vehicles", IEEE Control Systems 27(2), 2007; Paganelli et al.,
"Equivalent consumption minimization strategy for parallel hybrid powertrains", IEEE VTC
2002). ``hev_ecu.HevEcu`` decides with it.
"""

from __future__ import annotations

import math

from realtime_worker.model import em as em_model
from realtime_worker.model.battery import Battery
from realtime_worker.model.ice import Ice
from realtime_worker.model.params import EmParams, EnergyManagement, StrategyParams

ECMS: EnergyManagement = "ecms"  # StrategyParams.energy_management
ECMS_ICE_TORQUES = 17  # candidate ICE torques from 0 to the limit


def ecms_costs(s: StrategyParams, em: EmParams, t_in_dem: float, ice: Ice, w: float,
               soc_eff: float, bat: Battery, t_mot_max: float, t_gen_max: float,
               t_ice_max: float) -> tuple[float, float, float]:
    """Equivalent fuel rates [kg/s] at the input shaft speed ``w`` for the demand
    ``t_in_dem``: (electric driving, the best ICE-on split) and that split's ICE torque.
    Infinite: not possible (the EM or battery cannot carry it; the ICE below idle)."""
    p = ice.p
    eq = s.ecms_equivalence_factor + s.ecms_soc_gain * (s.soc_target - soc_eff)
    k = (eq if eq > 0.0 else 0.0) / p.fuel_lhv_j_kg
    bp = bat.p
    cost_off = math.inf
    if t_in_dem <= t_mot_max:
        p_el = em_model.electrical_power_w(em, t_in_dem, w)
        cost_off = k * (p_el / bp.eta_discharge if p_el > 0.0 else p_el * bp.eta_charge)
    best = math.inf
    best_t = 0.0
    if w >= p.idle_speed_rad_s:
        n = ECMS_ICE_TORQUES - 1
        for i in range(ECMS_ICE_TORQUES):
            t_ice = t_ice_max * i / n
            t_em = t_in_dem - t_ice
            if t_em > t_mot_max or t_em < -t_gen_max:
                continue
            p_el = em_model.electrical_power_w(em, t_em, w)
            c = p.fuel_rate(w, t_ice) + k * (p_el / bp.eta_discharge if p_el > 0.0
                                             else p_el * bp.eta_charge)
            if c < best:
                best = c
                best_t = t_ice
    return cost_off, best, best_t
