"""The charge-sustaining SOC control of the HEV-ECUs (pure): the effective SOC and the battery
power asked of a running ICE (the reasoning and its sources: ``hev_ecu``'s docstring)."""

from __future__ import annotations

from realtime_worker.model.params import StrategyParams

SOC_CONTROL_GAIN_UNIT = 0.01  # StrategyParams.soc_control_gain_w is per 1 % SOC deficit


def effective_soc(s: StrategyParams, soc: float, v_mps: float, m_kin_kg: float,
                  energy_nom_j: float) -> float:
    """SOC plus the share ``soc_target_kinetic_share`` of the kinetic energy 1/2 m v^2 that
    braking to rest will recuperate: what the SOC control compares with its target."""
    return soc + s.soc_target_kinetic_share * 0.5 * m_kin_kg * v_mps * v_mps / energy_nom_j


def soc_control_power_w(s: StrategyParams, soc_eff: float) -> float:
    """Battery power the SOC control asks of a running ICE: > 0 charging (load increase, up
    to load_increase_power_max_w), < 0 discharging (load reduction: the electric machine
    takes over part of the ICE's load, up to load_reduction_power_max_w). A P controller on
    soc_target - soc_eff with the dead band soc_control_deadband."""
    err = s.soc_target - soc_eff
    # within the dead band around the target: no SOC control (the paper's ICE single
    # operation, "no ICE load increasing is necessary"); outside it from 0 W up
    if err > s.soc_control_deadband:
        err -= s.soc_control_deadband
    elif err < -s.soc_control_deadband:
        err += s.soc_control_deadband
    else:
        return 0.0
    p = s.soc_control_gain_w * err / SOC_CONTROL_GAIN_UNIT
    if p > s.load_increase_power_max_w:
        return s.load_increase_power_max_w
    if p < -s.load_reduction_power_max_w:
        return -s.load_reduction_power_max_w
    return p
