"""Gearbox shifts: the DCT's clutch-to-clutch handover against hand values, a released clutch's
friction direction, the slip energy of a clutch that locks within a step (conservation), and
whole cycles at 1 kHz: no traction spike in any shift under drive, no gear hunting."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from realtime_worker.io.cycle_files import load_cycle
from realtime_worker.model.channels import CHANNEL_INDEX
from realtime_worker.model.drivetrain import Coupling, DrivetrainState
from realtime_worker.model.drivetrain import step as drivetrain_step
from realtime_worker.model.gearbox import UPSHIFT_PEDAL_MARGIN, Gearbox, ShiftPhase
from realtime_worker.model.params import VehicleParams
from realtime_worker.offline.simulate import run_cycle

DT = 0.001


def _dct(vp: VehicleParams) -> tuple[Gearbox, tuple[Coupling, Coupling]]:
    cp = vp.driving_clutch
    clutches = (Coupling(1.0, cp.capacity_max_nm, True), Coupling(1.0, 0.0, False))
    gb = Gearbox(vp.gearbox, cp, clutches)
    gb.set_radius(vp.body.wheel_radius_m)
    return gb, clutches


def test_dct_upshift_hands_over_then_synchronises_through_the_new_gears_clutch(
        hev: VehicleParams) -> None:
    """1 -> 2 under drive (100 Nm at the input): over the torque phase the on-coming clutch
    (C2, even gears) ramps to 1.2 x 100 Nm while C1 ramps down from 1.3 x 100 Nm; then C2,
    now the active clutch, carries 120 Nm while the input slows to 2nd gear's speed."""
    gb, (c1, c2) = _dct(hev)
    p = hev.gearbox
    v = 1.05 * p.upshift_rad_s_at_pedal1 / gb.k(1)  # above the full-pedal upshift line
    t_dem = 100.0
    gb.hold_timer_s = p.min_gear_hold_s
    gb.update(DT, v, gb.k(1) * v, 1.0, t_dem, 0.0, False, True)
    assert (gb.phase, gb.target_gear, gb.shaft_gear) == (ShiftPhase.TORQUE, 2, [1, 2])
    n = round(p.torque_phase_s / DT)
    for _ in range(n // 2 - 1):
        gb.update(DT, v, gb.k(1) * v, 1.0, t_dem, 0.0, False, True)
    lam = (n // 2) * DT / p.torque_phase_s
    assert c2.capacity_nm == pytest.approx(lam * 120.0)
    assert c1.capacity_nm == pytest.approx((1.0 - lam) * 130.0)
    for _ in range(n - n // 2):
        gb.update(DT, v, gb.k(1) * v, 1.0, t_dem, 0.0, False, True)
    assert (gb.phase, gb.active, gb.gear) == (ShiftPhase.SYNC, 1, 2)
    assert c1.capacity_nm == 0.0 and not c1.locked
    gb.update(DT, v, gb.k(1) * v, 1.0, t_dem, 0.0, False, True)  # inertia phase
    assert c2.capacity_nm == pytest.approx(120.0) and c1.capacity_nm == 0.0
    assert gb.sync_target_rad_s == pytest.approx(gb.k(2) * v)
    c2.locked = True  # synchronised: the shift ends in 2nd gear on C2
    gb.update(DT, v, gb.k(2) * v, 1.0, t_dem, 0.0, False, True)
    assert (gb.phase, gb.gear, gb.shifts) == (ShiftPhase.NONE, 2, 1)


def test_power_on_downshift_slips_the_off_going_clutch_the_way_the_input_must_go(
        hev: VehicleParams) -> None:
    """2 -> 1 with the pedal pressed: the inertia phase comes first, and the off-going clutch
    (locked so far) is released towards the faster 1st-gear speed (+1), whatever direction an
    earlier slip of it left."""
    gb, (c1, c2) = _dct(hev)
    p = hev.gearbox
    gb.shaft_gear = [3, 2]
    gb.active = 1
    gb._update_ratios()
    c1.capacity_nm, c1.locked = 0.0, False
    c2.capacity_nm, c2.locked, c2.slip_dir = 300.0, True, -1.0  # last slipped while coasting
    v = 0.9 * p.downshift_rad_s_at_pedal1 / gb.k(2)  # below the full-pedal downshift line
    gb.hold_timer_s = p.min_gear_hold_s
    gb.update(DT, v, gb.k(2) * v, 1.0, 50.0, 0.0, False, True)
    assert (gb.phase, gb.target_gear, gb.sync_first) == (ShiftPhase.SYNC, 1, True)
    gb.update(DT, v, gb.k(2) * v, 1.0, 50.0, 0.0, False, True)
    assert not c2.locked and c2.slip_dir == 1.0 and c2.capacity_nm == pytest.approx(50.0)


def test_a_released_clutch_at_zero_slip_drags_in_its_release_direction() -> None:
    """EM rotor (J = 0.05 kg m2, 80 Nm) on a clutch released at zero slip with 50 Nm
    capacity: the clutch passes +50 Nm to the vehicle, so the rotor accelerates at
    (80 - 50) / 0.05 = 600 rad/s2 and the vehicle (1500 kg, k = 10 /m) at 50 x 10 / 1500."""
    k0 = Coupling(1.0, 0.0, False)
    c = Coupling(10.0, 50.0, True)
    c.slip_dir = -1.0  # stale, from an earlier slip the other way
    s = DrivetrainState(k0, (c,))
    s.v, s.w_em = 5.0, 50.0
    c.release(1.0)
    drivetrain_step(s, DT, 0.15, 0.05, 1500.0, 0.0, 80.0, 0.0, 0.0, 0.0, 0.0, True)
    assert c.torque_nm == pytest.approx(50.0)
    assert s.w_em == pytest.approx(50.0 + 600.0 * DT)
    assert s.v == pytest.approx(5.0 + 50.0 * 10.0 / 1500.0 * DT)
    assert not c.locked


def test_slip_energy_of_a_clutch_that_locks_within_the_step_is_booked() -> None:
    """K0 (20 Nm) slips on an ICE 0.5 rad/s faster than the free EM rotor, no external
    torque: the slip closes within the step (by 20 / 0.15 + 20 / 0.05 = 533 rad/s2) and K0
    locks. Kinetic energy lost = slip loss x dt + join loss
    (conservation; before, the slip loss of that step was dropped once K0 had locked)."""
    j_ice, j_em = 0.15, 0.05
    k0 = Coupling(1.0, 20.0, False)  # 20 Nm: the slip closes within the 1 ms step
    c = Coupling(10.0, 0.0, False)  # driveline open: the EM body is free
    s = DrivetrainState(k0, (c,))
    s.w_ice, s.w_em = 100.5, 100.0
    ke0 = 0.5 * (j_ice * s.w_ice**2 + j_em * s.w_em**2)
    drivetrain_step(s, DT, j_ice, j_em, 1500.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, False)
    assert k0.locked and s.w_ice == s.w_em
    w = (j_ice * 100.5 + j_em * 100.0) / (j_ice + j_em)  # momentum conserved
    assert s.w_em == pytest.approx(w)
    ke1 = 0.5 * (j_ice + j_em) * w * w
    assert s.slip_loss_w > 0.0
    assert s.slip_loss_w * DT + s.join_loss_j == pytest.approx(ke0 - ke1, rel=1e-9)


def _col(rows: list[tuple[float, ...]], name: str) -> np.ndarray:
    j = CHANNEL_INDEX[name]
    return np.array([r[j] for r in rows])


@pytest.fixture(scope="module")
def nedc_1khz(hev: VehicleParams, conv: VehicleParams
              ) -> dict[str, tuple[list[tuple[float, ...]], VehicleParams]]:
    """The NEDC's ECE part (0-200 s: its three accelerations with the regulation's gear-change
    pauses) and its EUDC (780-1180 s), every 1 ms step kept."""
    nedc = load_cycle("nedc")
    return {f"{vp.name}@{a}": (run_cycle(replace(vp), nedc.slice(a, b), DT,
                                         output_rate_hz=1000.0).rows, vp)
            for vp in (hev, conv) for a, b in ((0.0, 200.0), (780.0, 1180.0))}


def test_no_traction_spike_in_any_shift_under_drive(nedc_1khz) -> None:
    """Every shift with the accelerator pressed passes drive torque through the clutches
    (their sum stays positive; net of the gearbox drag a light load may be slightly below
    zero), and no single 1 ms sample in or next to a shift falls more than 800 N below both
    its neighbours (a DCT upshift gave -1995 N for 1 ms: the inertia phase slipped the old
    gear's clutch; a power-on downshift released its clutch in a stale direction)."""
    for name, (rows, _) in nedc_1khz.items():
        f = _col(rows, "traction_force_n")
        phase = _col(rows, "shift_phase")
        drive = (_col(rows, "pedal_accel") > 0.02) & (_col(rows, "pedal_brake") == 0.0)
        shifting = (phase != 0) & drive
        assert shifting.any(), name
        t_clutch = _col(rows, "clutch_torque_nm")[shifting]
        assert t_clutch.min() > 0.0, (name, t_clutch.min())
        near_shift = np.convolve(phase != 0, np.ones(11), "same")[1:-1] > 0  # +-5 ms
        spikes = np.nonzero((f[1:-1] < f[:-2] - 800.0) & (f[1:-1] < f[2:] - 800.0)
                            & near_shift)[0]
        assert spikes.size == 0, (name, _col(rows, "time_s")[spikes + 1][:5])


def test_each_shift_ends_locked_in_its_own_gear(nedc_1khz) -> None:
    """After every completed shift the locked clutch is the new gear's: the gearbox input
    turns at k_gear x v (EM speed on the P2, its input shaft on the conventional car)."""
    for name, (rows, vp) in nedc_1khz.items():
        gb, _ = _dct(vp)
        phase = _col(rows, "shift_phase")
        ends = np.nonzero((phase[:-1] != 0) & (phase[1:] == 0))[0] + 1
        assert ends.size > 5, name
        gear = _col(rows, "gear")
        locked = _col(rows, "k2_state") == 2.0
        w_in = _col(rows, "em_speed_rad_s")
        v = _col(rows, "speed_mps")
        ok = 0
        for i in ends:
            j = min(i + 50, len(rows) - 1)  # 50 ms later, still in that gear and locked
            if gear[j] == gear[i] and locked[j] and v[j] > 1.0:
                k = w_in[j] / v[j]
                assert k == pytest.approx(gb.k(int(gear[j])), rel=1e-6), (name, gear[j], k)
                ok += 1
        assert ok > 5, name


def _up_then_down(rows: list[tuple[float, ...]], within_s: float
                  ) -> list[tuple[float, int, int]]:
    """(time, gear, gear in between) of each upshift g -> g+1 followed by the downshift back
    to g within `within_s`, with no brake pedal between and the accelerator pressed by less
    than the shift schedule's hysteresis margin more: the gearbox undoing its own decision."""
    t = _col(rows, "time_s")
    g = _col(rows, "gear")
    pedal = _col(rows, "pedal_accel")
    brake = _col(rows, "pedal_brake") > 0.0
    ch = np.nonzero(np.diff(g))[0] + 1
    out = []
    for a, b in zip(ch[:-1], ch[1:], strict=True):
        if (g[a] > g[a - 1] and g[b] == g[a - 1] and t[b] - t[a] < within_s
                and not brake[a:b].any() and pedal[b - 1] - pedal[a - 1] < UPSHIFT_PEDAL_MARGIN):
            out.append((float(t[b]), int(g[a - 1]), int(g[a])))
    return out


@pytest.mark.parametrize("cycle", ["nedc", "wltc_class3b"])
def test_no_gear_hunting(runs, hev: VehicleParams, conv: VehicleParams, cycle: str) -> None:
    """No upshift is undone within 4 s unless the driver braked or pressed on by the
    schedule's margin (the NEDC's first accelerations shifted 1-2-1-2 and 3-4-3-4: an upshift
    in the regulation's gear-change pause, then a downshift as soon as the pedal was pressed).
    A downshift for a firmer pedal followed by the upshift once it is released is the driver's
    demand changing, not hunting (WLTC class 3b has 11 of them on the P2)."""
    for vp in (hev, conv):
        rows = runs(vp, cycle).rows
        assert len(np.nonzero(np.diff(_col(rows, "gear")))[0]) > 20, (vp.name, cycle)
        assert _up_then_down(rows, 4.0) == [], (vp.name, cycle)
