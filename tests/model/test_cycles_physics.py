"""Whole drive cycles: trace following, conservation of energy, Eq. 7, the paper's targets.

The NEDC and WLTC runs take about a minute each at dt = 1 ms; they are computed once per
session (tests/model/conftest.py) and shared.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from realtime_worker.io.cycle_files import load_cycle
from realtime_worker.model.hev_ecu import HevMode, IceOnReason
from realtime_worker.model.params import BodyParams, VehicleParams
from realtime_worker.model.simulation import CHANNEL_INDEX

pytestmark = pytest.mark.slow

_GL3 = ((-math.sqrt(0.6), 5 / 9), (0.0, 8 / 9), (math.sqrt(0.6), 5 / 9))  # exact to degree 5


def eq7_interval_energies(b: BodyParams, cycle: str) -> list[float]:
    """Integral of Eq. 7, P = (F_rol + F_air + F_gra + F_acc) v, over each 1 s interval of the
    trace (piecewise-linear speed, flat road). The integrand is a polynomial of degree 5 in t,
    so 3-point Gauss-Legendre is exact."""
    c = load_cycle(cycle)
    out = []
    m = b.mass_kg
    for i in range(len(c.time_s) - 1):
        t0, t1 = c.time_s[i], c.time_s[i + 1]
        v0, v1 = c.speed_mps[i], c.speed_mps[i + 1]
        a = (v1 - v0) / (t1 - t0)
        e = 0.0
        for x, w in _GL3:
            v = v0 + a * (t1 - t0) * (x + 1) / 2
            fr = b.f_r0 + b.f_r1_s_m * v + b.f_r4_s4_m4 * v**4
            f = m * b.gravity_m_s2 * fr + 0.5 * b.drag_coeff * b.frontal_area_m2 \
                * b.air_density_kg_m3 * v * v + b.rot_mass_coeff * m * a
            e += w * f * v * (t1 - t0) / 2
        out.append(e)
    return out


@pytest.mark.parametrize("cycle", ["nedc", "wltc_class3b"])
def test_hev_follows_the_trace_and_conserves_energy(runs, hev: VehicleParams, cycle: str) -> None:
    s = runs(hev, cycle).summary
    assert s["trace_violation_share"] == 0.0  # within +-2 km/h / +-1 s all of the time
    assert s["speed_error_max_kmh"] < 2.0
    assert abs(s["energy_balance_residual_share"]) <= 1e-3
    e = s["energy_j"]
    # every loss path is active and positive (none silently zero)
    for k in ("ice_loss", "em_loss", "battery_loss", "gearbox_loss", "clutch_loss", "rolling",
              "air"):
        assert e[k] > 0.0, k
    assert e["friction_brakes"] >= 0.0
    expected = load_cycle(cycle)
    assert s["duration_s"] == pytest.approx(expected.duration_s, abs=1e-6)


@pytest.mark.parametrize("cycle", ["nedc", "wltc_class3b"])
def test_wheel_energy_matches_eq7_on_the_trace(runs, hev: VehicleParams, cycle: str) -> None:
    s = runs(hev, cycle).summary
    ints = eq7_interval_energies(hev.body, cycle)
    pos = sum(e for e in ints if e > 0)
    neg = sum(e for e in ints if e < 0)
    assert s["wheel_energy_pos_j"] == pytest.approx(pos, rel=5e-3)
    assert s["wheel_energy_neg_j"] == pytest.approx(neg, rel=5e-3)


def test_conventional_twin_follows_and_conserves(runs, conv: VehicleParams) -> None:
    s = runs(conv, "nedc").summary
    assert s["trace_violation_share"] == 0.0
    assert abs(s["energy_balance_residual_share"]) <= 1e-3
    assert s["mode_time_share"]["ice_only"] == 1.0


def test_hev_is_charge_sustaining_on_wltc(runs, hev: VehicleParams) -> None:
    s = runs(hev, "wltc_class3b").summary
    assert abs(s["soc_end"] - s["soc_start"]) <= 0.02


def test_hev_saves_at_least_20_percent_fuel_on_nedc(runs, hev: VehicleParams,
                                                    conv: VehicleParams) -> None:
    h = runs(hev, "nedc").summary
    c = runs(conv, "nedc").summary
    saving = 1.0 - h["fuel_l_per_100km_soc_corrected"] / c["fuel_l_per_100km_soc_corrected"]
    assert saving >= 0.20, (h["fuel_l_per_100km_soc_corrected"], c["fuel_l_per_100km"])
    # the correction is the energy-equivalent fuel of the SOC change
    d_soc_j = (h["soc_end"] - h["soc_start"]) * hev.battery.energy_nom_j  # type: ignore[union-attr]
    corr_kg = d_soc_j / (h["soc_correction_eta_chain"] * hev.ice.fuel_lhv_j_kg)
    l100 = (h["fuel_kg"] - corr_kg) / hev.ice.fuel_density_kg_l * 100 / h["distance_km"]
    assert h["fuel_l_per_100km_soc_corrected"] == pytest.approx(l100, rel=1e-9)


def _col(rows: list[tuple[float, ...]], name: str) -> np.ndarray:
    j = CHANNEL_INDEX[name]
    return np.array([r[j] for r in rows])


def test_eudc_shows_the_sequence_of_fig7(runs, hev: VehicleParams) -> None:
    """Paper Fig. 7 (EUDC of NEDC, t = 780..1180 s), started so that SOC crosses the 50 %
    threshold during the 50 km/h electric phase, as in the paper."""
    out = runs(hev, "nedc", soc_init=0.516, t0=780.0, t1=1180.0)
    r = out.rows
    t = _col(r, "time_s") + 780.0
    v = _col(r, "speed_mps") * 3.6
    mode = _col(r, "hev_mode").astype(int)
    ice_on = _col(r, "ice_on") > 0.5
    gear = _col(r, "gear")
    soc = _col(r, "soc")
    t_em = _col(r, "em_torque_nm")
    k0 = _col(r, "k0_state")
    reasons = _col(r, "ice_on_reasons").astype(int)
    # 1. electric start from standstill
    launch = (t > 800) & (t < 804) & (v > 1)
    assert launch.any() and (mode[launch] == HevMode.ELECTRIC.value).all()
    assert not ice_on[launch].any()
    # 2. the ICE starts during the first acceleration once the e-drive limit is exceeded,
    #    with an EM torque peak while the EM also spins the ICE up
    first_acc = (t > 800) & (t < 842)
    starting = first_acc & (mode == HevMode.ICE_START.value)
    assert starting.any()
    i_start = np.argmax(starting)
    assert reasons[i_start] & (IceOnReason.POWER | IceOnReason.SPEED | IceOnReason.TORQUE)
    before = t_em[max(0, i_start - 20):i_start]
    assert t_em[starting].max() > before.max()
    # 3. up to sixth gear at 70 km/h, driven by the ICE; "the first constant speed phase of
    #    70 kph, where no ICE load increase is used" (the SOC is above the limit there)
    cruise70 = (t > 850) & (t < 885)
    assert (gear[cruise70] == 6).all() and ice_on[cruise70].all()
    assert not (mode[cruise70] == HevMode.LOAD_INCREASE.value).any()
    # 4. electric driving at 50 km/h with SOC falling
    cruise50 = (t > 910) & (t < 960)
    assert (mode[cruise50] == HevMode.ELECTRIC.value).all() and not ice_on[cruise50].any()
    assert soc[cruise50][-1] < soc[cruise50][0]
    # 5. ICE restart on the next acceleration
    acc2 = (t > 965) & (t < 985)
    assert ice_on[acc2].any()
    # 6. load increase once SOC is below 50 %, kept above it by the hysteresis
    li = mode == HevMode.LOAD_INCREASE.value
    assert li[t > 960].any()
    first_li = np.argmax(li & (t > 960))
    assert soc[:first_li].min() < 0.50
    assert (li & (soc > 0.50)).any()
    assert (t_em[li] < 0).all()  # EM as generator
    # 7. recuperation with K0 open and the ICE off in the final deceleration
    decel = (t > 1125) & (t < 1155)
    assert (mode[decel] == HevMode.RECUPERATION.value).mean() > 0.9
    rec = decel & (mode == HevMode.RECUPERATION.value)
    # K0 opens through its actuator (400 Nm at 4000 Nm/s: 0.1 s); from 0.5 s on it is open
    t_rec0 = t[np.argmax(rec)]
    settled = rec & (t > t_rec0 + 0.5)
    assert settled.sum() > 0.8 * rec.sum()
    assert (k0[settled] == 0).all() and not ice_on[settled].any() and (t_em[settled] < 0).all()
