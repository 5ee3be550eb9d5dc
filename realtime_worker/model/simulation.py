"""One forward-looking vehicle simulation step, in one function (pure: no I/O, no clocks).

Order of a step (FASTSim-style two passes):

1. trace: target speed, previewed target acceleration, grade;
2. limits ("what can each component do now"): drive force the powertrain can deliver at the
   wheels in the current gear (ICE full load + EM within battery limits), brake force;
3. driver: pedals from PID + feed-forward;
4. HEV-ECU (or conventional ECU): operating mode, torque split, K0 and brake commands;
5. GB-ECU: shift decisions and driving-clutch capacities;
6. components: ICE torque lags (or the measured torque from the bench), EM torque limits;
7. drivetrain: accelerations, speeds, clutch lock-up (``drivetrain.step``);
8. electrics: EM electrical power + auxiliaries -> battery (Eqs. 11-14);
9. energy bookkeeping and the sample of all channels.

The same ``Simulation.step`` runs offline (as fast as possible) and in the real-time worker.
"""

from __future__ import annotations

from dataclasses import dataclass
from enum import Enum

from realtime_worker.model import em as em_model
from realtime_worker.model import vehicle as veh
from realtime_worker.model.battery import Battery
from realtime_worker.model.clutch import ClutchState, actuate, clutch_state
from realtime_worker.model.cycles import Cycle
from realtime_worker.model.driver import Driver
from realtime_worker.model.drivetrain import Coupling, DrivetrainState
from realtime_worker.model.drivetrain import step as drivetrain_step
from realtime_worker.model.gearbox import Gearbox, ShiftPhase
from realtime_worker.model.gearbox_oil import GearboxOil, GearboxOilSetup
from realtime_worker.model.hev_ecu import ConventionalEcu, EcuOutput, HevEcu, HevMode
from realtime_worker.model.ice import Ice, IceState
from realtime_worker.model.ice_thermal_link import ThermalIce, ThermalIceSetup
from realtime_worker.model.params import (
    DriverParams,
    GearboxKind,
    StrategyParams,
    Topology,
    VehicleParams,
)


class IceSource(Enum):
    MAP = "map"  # simulated map-based ICE
    BENCH = "bench"  # the real engine on the test bench: measured torque and fuel flow
    THERMAL = "thermal"  # map ICE + friction model + 18-node thermal network (ice_thermal_link)
    # an FMU outside the model (FmuLink in realtime_worker/setup/build.py): its torque and fuel
    # flow enter through set_measured_ice() exactly like a bench measurement
    FMU = "fmu"


@dataclass(frozen=True, slots=True)
class Channel:
    name: str
    unit: str
    lo: float  # plausible range, for plots and plausibility checks
    hi: float
    description: str = ""
    # (value, text) of a state channel: the MDF4 value-to-text conversion of the channel
    value_texts: tuple[tuple[int, str], ...] = ()


def state_names(states: type[Enum]) -> tuple[tuple[int, str], ...]:
    """(value, name) of each member of an integer-valued state enum: the one naming of states
    in recordings, events and status (``HevMode.ELECTRIC`` -> ``(1, "electric")``)."""
    return tuple((int(m.value), m.name.lower()) for m in states)


CHANNELS: tuple[Channel, ...] = (
    Channel("time_s", "s", 0.0, 1e6, "model time"),
    Channel("speed_target_mps", "m/s", 0.0, 80.0, "trace target speed"),
    Channel("speed_mps", "m/s", 0.0, 80.0, "vehicle speed (Eq. 9)"),
    Channel("distance_m", "m", 0.0, 1e7, "distance (Eq. 10)"),
    Channel("accel_mps2", "m/s^2", -10.0, 10.0, "vehicle acceleration (Eq. 8)"),
    Channel("grade_rad", "rad", -0.5, 0.5, "road grade"),
    Channel("pedal_accel", "1", 0.0, 1.0, "accelerator pedal"),
    Channel("pedal_brake", "1", 0.0, 1.0, "brake pedal"),
    Channel("traction_force_n", "N", -2e4, 2e4,
            "powertrain force at the wheels, net of gearbox loss"),
    Channel("brake_force_n", "N", 0.0, 3e4, "friction brake force"),
    Channel("f_roll_n", "N", 0.0, 2e3, "rolling resistance (Eq. 2)"),
    Channel("f_air_n", "N", 0.0, 5e3, "air resistance (Eq. 4)"),
    Channel("f_grade_n", "N", -1e4, 1e4, "gradient resistance (Eq. 5)"),
    Channel("gear", "1", 0.0, 10.0, "active gear"),
    Channel("shift_phase", "1", 0.0, 4.0, "gear change phase (ShiftPhase)",
            state_names(ShiftPhase)),
    Channel("hev_mode", "1", 0.0, 7.0, "HEV operating mode (HevMode, docs/architecture.md)",
            state_names(HevMode)),
    Channel("ice_on_reasons", "1", 0.0, 255.0, "IceOnReason bit flags"),
    Channel("k0_state", "1", 0.0, 2.0, "separating clutch K0 (ClutchState)",
            state_names(ClutchState)),
    Channel("k2_state", "1", 0.0, 2.0, "driving clutch carrying the torque (ClutchState)",
            state_names(ClutchState)),
    Channel("ice_on", "1", 0.0, 1.0, "ICE fuelled and running"),
    Channel("ice_speed_rad_s", "rad/s", -10.0, 800.0, "crank speed"),
    Channel("ice_torque_nm", "N*m", -100.0, 450.0, "ICE effective torque"),
    Channel("ice_torque_target_nm", "N*m", -100.0, 450.0, "ICE torque requested by the ECU"),
    Channel("fuel_rate_kg_s", "kg/s", 0.0, 0.02, "fuel mass flow"),
    Channel("fuel_mass_kg", "kg", 0.0, 1e3, "fuel used since start"),
    Channel("em_speed_rad_s", "rad/s", -100.0, 1000.0, "EM rotor speed"),
    Channel("em_torque_nm", "N*m", -400.0, 400.0, "EM torque"),
    Channel("em_power_el_w", "W", -1.5e5, 1.5e5, "EM electrical power (+ motoring)"),
    Channel("battery_power_w", "W", -1.5e5, 1.5e5, "battery terminal power (+ discharge)"),
    Channel("soc", "1", 0.0, 1.0, "state of charge (Eq. 14)"),
    Channel("k0_torque_nm", "N*m", -500.0, 500.0, "torque through K0"),
    Channel("clutch_torque_nm", "N*m", -1000.0, 1000.0, "torque into the gearbox"),
    Channel("gearbox_loss_w", "W", 0.0, 2e4, "gearbox and axle loss power"),
    Channel("clutch_loss_w", "W", 0.0, 1e5, "clutch slip power"),
    # thermal ICE only (issue 6); NaN with the map / bench / FMU ICE, which have no engine
    # temperatures in the model (the bench's measured ones are bench_coolant_temp_k etc.)
    Channel("coolant_temp_k", "K", 230.0, 400.0, "coolant at the head outlet (thermal ICE)"),
    Channel("oil_temp_k", "K", 230.0, 430.0, "oil sump temperature (thermal ICE)"),
    Channel("friction_torque_nm", "N*m", 0.0, 100.0,
            "rubbing friction + auxiliaries of the friction model (thermal ICE)"),
    Channel("catalyst_temp_k", "K", 230.0, 1400.0,
            "catalyst front segment (thermal ICE, model/catalyst.py)"),
    Channel("catalyst_heating", "1", 0.0, 1.0,
            "engine ECU's catalyst-heating phase running (thermal ICE; 1 = on)"),
    Channel("gearbox_oil_temp_k", "K", 230.0, 420.0,
            "gearbox oil (thermal-ICE runs, model/gearbox_oil.py; NaN: warm gearbox assumed)"),
)
CHANNEL_INDEX = {c.name: i for i, c in enumerate(CHANNELS)}
_NAN = float("nan")


class Energy:
    """Energy accounting [J]; every term is positive in the direction its name says."""

    __slots__ = (
        "fuel", "ice_work", "em_work", "em_el", "battery_loss", "aux",
        "gearbox_loss", "clutch_loss", "brake", "roll", "air", "grade", "ke_start", "ke_end",
        "bat_start", "bat_end", "wheel_pos", "wheel_neg", "_wheel_bin", "_bin_end_s",
        # thermal ICE only: work of the friction above the hot reference. It is part of
        # ice_loss() already (extra fuel in ``fuel``, less torque in ``ice_work``), so it is
        # reported, never added to the residual a second time.
        "ice_friction_extra",
    )
    # declared for the type checker (the slots above hold them; all start at 0.0)
    fuel: float
    ice_work: float
    em_work: float
    em_el: float
    battery_loss: float
    aux: float
    gearbox_loss: float
    clutch_loss: float
    brake: float
    roll: float
    air: float
    grade: float
    ke_start: float
    ke_end: float
    bat_start: float
    bat_end: float
    wheel_pos: float
    wheel_neg: float
    _wheel_bin: float
    _bin_end_s: float
    ice_friction_extra: float

    def __init__(self) -> None:
        for k in self.__slots__:
            setattr(self, k, 0.0)
        self._bin_end_s = 1.0

    def ice_loss(self) -> float:
        return self.fuel - self.ice_work

    def em_loss(self) -> float:
        return self.em_el - self.em_work

    def residual(self) -> float:
        """Fuel + battery energy in - (wheel-side uses + every loss + stored kinetic energy)."""
        e_in = self.fuel + (self.bat_start - self.bat_end)
        e_out = (
            self.ice_loss() + self.em_loss() + self.battery_loss + self.aux + self.gearbox_loss
            + self.clutch_loss + self.brake + self.roll + self.air + self.grade
            + (self.ke_end - self.ke_start)
        )
        return e_in - e_out


class Simulation:
    """The whole vehicle; ``step()`` advances it by ``dt_s``."""

    __slots__ = (
        "vp", "cycle", "dt_s", "ice_source", "t_s", "step_index", "distance_m", "body",
        "m_veh", "driver", "ice", "battery", "dt", "k0", "clutches", "gearbox", "ecu", "cecu",
        "energy", "sample", "safe_stop", "v_target", "f_drive_max_n", "measured_torque_nm",
        "measured_fuel_kg_s", "t_em_nm", "p_em_el_w", "p_bus_w", "last_out", "fuel_kg",
        "hybrid", "finished", "n_steps", "_j_em", "thermal", "gearbox_oil",
    )

    def __init__(
        self,
        vp: VehicleParams,
        cycle: Cycle,
        dt_s: float = 0.001,
        ice_source: IceSource = IceSource.MAP,
        thermal: ThermalIceSetup | None = None,
        gearbox_oil: GearboxOilSetup | None = None,
    ) -> None:
        if not 1e-5 <= dt_s <= 0.1:
            raise ValueError(f"dt_s must be within [1e-5, 0.1] s, got {dt_s}")
        self.vp = vp
        self.cycle = cycle
        self.dt_s = dt_s
        self.ice_source = ice_source
        if (ice_source is IceSource.THERMAL) != (thermal is not None):
            raise ValueError("IceSource.THERMAL needs a ThermalIceSetup, other sources none")
        self.thermal = ThermalIce(thermal, vp.ice.fuel_lhv_j_kg) if thermal is not None else None
        self.t_s = 0.0
        self.step_index = 0
        self.distance_m = 0.0
        self.body = vp.body
        self.m_veh = veh.effective_mass_kg(vp.body)
        self.hybrid = vp.topology is Topology.PARALLEL_P2
        self.driver = Driver(vp.driver)
        self.ice = Ice(vp.ice, running=not self.hybrid)
        cp = vp.driving_clutch
        n_cl = 2 if vp.gearbox.kind is GearboxKind.DCT else 1
        self.clutches = tuple(Coupling(1.0, cp.capacity_max_nm, i == 0) for i in range(n_cl))
        if self.hybrid:
            assert vp.em is not None and vp.battery is not None and vp.k0 is not None
            assert vp.strategy is not None
            self.k0 = Coupling(1.0, 0.0, False)
            self.battery = Battery(vp.battery, vp.soc_init)
            self._j_em = vp.em.inertia_kg_m2
            self.ecu: HevEcu | None = HevEcu(
                vp.strategy, vp.em, vp.k0.capacity_max_nm, vp.ice.inertia_kg_m2, self._j_em
            )
            self.cecu: ConventionalEcu | None = None
        else:
            self.k0 = Coupling(1.0, float("inf"), True)  # rigid: no separating clutch
            self.battery = None  # type: ignore[assignment]
            self._j_em = 0.02  # gearbox input shaft and clutch drums
            self.ecu = None
            self.cecu = ConventionalEcu(vp.ice.inertia_kg_m2 + self._j_em)
        self.dt = DrivetrainState(self.k0, self.clutches)
        self.gearbox = Gearbox(vp.gearbox, cp, self.clutches)
        self.gearbox.set_radius(vp.body.wheel_radius_m)
        # None: the gearbox stays at its warm loss maps (map / bench / FMU ICE runs)
        self.gearbox_oil = GearboxOil(gearbox_oil) if gearbox_oil is not None else None
        self.gearbox.oil = self.gearbox_oil
        if not self.hybrid:  # conventional starts idling with the clutch open
            self.dt.w_ice = vp.ice.idle_speed_rad_s
            self.dt.w_em = vp.ice.idle_speed_rad_s
            self.clutches[0].locked = False
            self.clutches[0].capacity_nm = 0.0
        self.energy = Energy()
        self.energy.ke_start = self._kinetic()
        self.energy.ke_end = self.energy.ke_start
        if self.battery is not None:
            self.energy.bat_start = self.battery.energy_j
            self.energy.bat_end = self.battery.energy_j
        self.safe_stop = False
        self.v_target = 0.0
        self.f_drive_max_n = 0.0
        self.measured_torque_nm = 0.0
        self.measured_fuel_kg_s = 0.0
        self.t_em_nm = 0.0
        self.p_em_el_w = 0.0
        self.p_bus_w = 0.0
        self.fuel_kg = 0.0
        self.finished = False
        self.n_steps = max(1, round(cycle.duration_s / dt_s))
        self.last_out: EcuOutput | None = None
        self.sample: tuple[float, ...] = self._make_sample(0.0, 0.0, 0.0, 0.0, 0.0, 0.0)

    # -- live parameters (swapped whole, at a step boundary) -------------------------------
    def set_strategy(self, s: StrategyParams) -> None:
        if self.ecu is not None:
            self.ecu.s = s

    def set_driver(self, p: DriverParams) -> None:
        self.driver.p = p

    @property
    def strategy(self) -> StrategyParams | None:
        return self.ecu.s if self.ecu is not None else None

    # -- bench link ---------------------------------------------------------------------------
    def set_measured_ice(self, torque_nm: float, fuel_rate_kg_s: float) -> None:
        self.measured_torque_nm = torque_nm
        self.measured_fuel_kg_s = fuel_rate_kg_s

    def set_measured_temperatures(self, coolant_k: float, oil_k: float) -> None:
        """Bench (or FMU) mode: engine temperatures for the HEV-ECU's warm-up strategy.
        With the thermal ICE the model sets them itself every step."""
        if self.ecu is not None:
            self.ecu.coolant_temp_k = coolant_k
            self.ecu.oil_temp_k = oil_k

    @property
    def crank_speed_setpoint_rad_s(self) -> float:
        return self.dt.w_ice

    @property
    def ice_pedal_setpoint(self) -> float:
        o = self.last_out
        if o is None or not o.ice_enable:
            return 0.0
        return self.ice.pedal_for_torque(self.dt.w_ice, o.t_ice_target_nm)

    @property
    def ice_enable(self) -> bool:
        o = self.last_out
        return bool(o is not None and o.ice_enable)

    # -- the step -------------------------------------------------------------------------------
    def step(self) -> None:
        dt = self.dt_s
        d = self.dt
        b = self.body
        vp = self.vp
        gb = self.gearbox
        t_next = (self.step_index + 1) * dt  # from the step count: no accumulated rounding
        # 1. trace
        v_tgt = self.cycle.speed_at(t_next)
        a_ff = self.cycle.accel_at(self.t_s + vp.driver.preview_s)
        grade = self.cycle.grade_at(self.t_s)
        v = d.v
        f_roll = veh.rolling_resistance_n(b, v)
        f_air = veh.air_resistance_n(b, v)
        f_grade = veh.gradient_resistance_n(b, grade)
        # 2. limits: what the powertrain can deliver at the wheels now
        k = gb.k_active()
        w_in = k * v
        w_ice_lim = w_in if w_in > vp.ice.idle_speed_rad_s else vp.ice.idle_speed_rad_s
        t_in_max = self.ice.max_torque_nm(w_ice_lim)
        t_mot = t_gen = 0.0
        if self.ecu is not None:
            t_mot, t_gen = self.ecu.em_torque_bounds(self.battery, d.w_em)
            t_in_max += t_mot
        f_drive_max = t_in_max * k
        self.f_drive_max_n = f_drive_max
        # inertia the driver has to accelerate: vehicle plus reflected rotating parts
        j_in = self._j_em + (vp.ice.inertia_kg_m2 if d.k0.locked else 0.0)
        m_ff = self.m_veh + j_in * k * k
        v_prev = self.cycle.speed_at(self.t_s + vp.driver.preview_s)
        f_ff = m_ff * a_ff + veh.road_load_n(b, v_prev, grade)
        # 3. driver
        drv = self.driver
        if self.safe_stop:
            drv.pedal_accel = 0.0
            drv.pedal_brake = 1.0 if v > 0.0 else drv.p.standstill_brake
        else:
            drv.step(dt, v, v_tgt, v_prev, f_ff, f_drive_max, b.brake_force_max_n)
        f_drive_dem = drv.pedal_accel * f_drive_max
        f_brake_dem = veh.brake_force_n(b, drv.pedal_brake)
        # 4. supervisory ECU
        th = self.thermal
        if th is not None and self.ecu is not None:
            self.ecu.coolant_temp_k = th.engine.coolant_temp_k
            self.ecu.oil_temp_k = th.engine.oil_temp_k
            self.ecu.catalyst_heating = th.catalyst_heating
        if self.ecu is not None:
            o = self.ecu.step(dt, v, f_drive_dem, f_brake_dem, k, self.ice, d.w_ice, d.w_em,
                              d.k0.locked, self.battery, gb.sync_target_rad_s, t_mot, t_gen)
        else:
            assert self.cecu is not None
            o = self.cecu.step(v, f_drive_dem, f_brake_dem, k, self.ice, d.w_em,
                               gb.sync_target_rad_s)
        if self.safe_stop:
            o.t_em_nm = 0.0
            o.ice_enable = False
            o.k0_capacity_nm = 0.0 if self.hybrid else o.k0_capacity_nm
            o.open_driveline = True
            o.f_brake_friction_n = f_brake_dem
        self.last_out = o
        # 5. GB-ECU and clutches
        accelerating = drv.pedal_accel > 0.05
        gb.update(dt, v, d.w_em, drv.pedal_accel, o.t_demand_in_nm, o.min_input_rad_s,
                  o.open_driveline, accelerating)
        if self.hybrid:
            assert vp.k0 is not None
            actuate(self.k0, o.k0_capacity_nm, vp.k0.ramp_nm_s, dt)
        if self.safe_stop:
            # safe stop opens every clutch in this step (not through the actuator ramps)
            for c in self.clutches:
                c.capacity_nm = 0.0
                c.locked = False
            if self.hybrid:
                self.k0.capacity_nm = 0.0
                self.k0.locked = False
        # 6. components
        src = self.ice_source
        if src is IceSource.MAP:
            self.ice.step(dt, d.w_ice, o.t_ice_target_nm, o.ice_enable)
        elif th is not None:
            # thermal ICE: the torque structure asks the map for target + extra friction,
            # the effective torque is the map torque minus it (module ice_thermal_link)
            d_fr = th.begin(d.w_ice, self.ice.torque_nm)
            tgt = o.t_ice_target_nm
            self.ice.step(dt, d.w_ice, tgt + d_fr if tgt > 0.0 else tgt, o.ice_enable)
            self.ice.torque_nm -= d_fr
            # cold-start enrichment and catalyst heating: more fuel for the same torque
            self.ice.fuel_rate_kg_s = th.cold_start_fuel(dt, self.ice.fuel_rate_kg_s,
                                                         self.ice.starts)
        else:  # BENCH or FMU: measured (or co-simulated) torque and fuel flow
            self.ice.state = (IceState.CRANKING if self.ice.state is IceState.OFF else
                              self.ice.state) if o.ice_enable else IceState.OFF
            self.ice.set_measured(self.measured_torque_nm, self.measured_fuel_kg_s, d.w_ice)
        t_ice = self.ice.torque_nm
        t_alt = 0.0
        if vp.ice.accessory_power_w > 0.0 and self.ice.state is IceState.RUNNING:
            w_alt = d.w_ice if d.w_ice > vp.ice.idle_speed_rad_s else vp.ice.idle_speed_rad_s
            t_alt = vp.ice.accessory_power_w / vp.ice.alternator_efficiency / w_alt
        t_em = o.t_em_nm if self.hybrid else 0.0
        self.t_em_nm = t_em
        f_gb = gb.loss_force_n(v, gb.transmitted_torque_nm())
        # 7. drivetrain
        ice_unfuelled = self.ice.fuel_rate_kg_s <= 0.0
        drivetrain_step(d, dt, vp.ice.inertia_kg_m2, self._j_em, self.m_veh, t_ice - t_alt, t_em,
                        -(f_air + f_grade), f_roll, o.f_brake_friction_n, f_gb, ice_unfuelled)
        # 8. electrics
        e = self.energy
        if self.hybrid:
            assert vp.em is not None
            p_el = em_model.electrical_power_w(vp.em, t_em, d.w_em_mean)
            self.p_em_el_w = p_el
            self.p_bus_w = p_el + self.battery.p.aux_power_w
            self.battery.step(dt, self.p_bus_w)
            e.em_el += p_el * dt
            e.em_work += t_em * d.w_em_mean * dt
            e.battery_loss += self.battery.loss_w * dt
            e.aux += self.battery.p.aux_power_w * dt
            e.bat_end = self.battery.energy_j
        # 9. bookkeeping
        fuel = self.ice.fuel_rate_kg_s * dt
        self.fuel_kg += fuel
        e.fuel += fuel * vp.ice.fuel_lhv_j_kg
        e.ice_work += (d.t_ice_applied_nm + t_alt) * d.w_ice_mean * dt
        e.aux += t_alt * d.w_ice_mean * dt
        if th is not None:
            e.ice_friction_extra += th.d_friction_nm * d.w_ice_mean * dt
            th.finish(dt, self.ice.torque_nm, d.v_mean)
        vm = d.v_mean
        slip_w = 0.0
        if not d.k0.locked:
            slip_w += d.k0.torque_nm * (d.w_ice_mean - d.w_em_mean)
        t_cl = 0.0
        f_tr = 0.0
        for c in self.clutches:
            t_cl += c.torque_nm
            f_tr += c.torque_nm * c.ratio
            if not c.locked:
                slip_w += c.torque_nm * (d.w_em_mean - c.ratio * vm)
        e.clutch_loss += slip_w * dt + d.join_loss_j
        p_gb = d.f_gbloss_applied_n * vm
        e.gearbox_loss += p_gb * dt
        oil = self.gearbox_oil
        if oil is not None:  # the loss heats the oil; the cold extra in the same proportion
            p_x = p_gb * (oil.last_extra_nm * gb.k_active() / f_gb) if f_gb > 0.0 else 0.0
            oil.step(dt, p_gb, p_x, vm)
        e.brake += d.f_brake_applied_n * vm * dt
        e.roll += d.f_roll_applied_n * vm * dt
        e.air += f_air * vm * dt
        e.grade += f_grade * vm * dt
        f_traction = f_tr - d.f_gbloss_applied_n
        z = f_traction - d.f_brake_applied_n  # Eq. 1: Z = F_rol + F_air + F_gra + F_acc
        e._wheel_bin += z * vm * dt
        self.t_s = t_next
        self.step_index += 1
        if self.t_s >= e._bin_end_s - 1e-9:
            if e._wheel_bin >= 0.0:
                e.wheel_pos += e._wheel_bin
            else:
                e.wheel_neg += e._wheel_bin
            e._wheel_bin = 0.0
            e._bin_end_s += 1.0
        e.ke_end = self._kinetic()
        self.distance_m += vm * dt
        self.v_target = v_tgt
        if self.step_index >= self.n_steps:
            self.finished = True
        self.sample = self._make_sample(f_traction, f_roll, f_air, f_grade, t_cl, slip_w)

    def _kinetic(self) -> float:
        d = self.dt
        return 0.5 * (self.vp.ice.inertia_kg_m2 * d.w_ice * d.w_ice
                      + self._j_em * d.w_em * d.w_em + self.m_veh * d.v * d.v)

    def _make_sample(
        self, f_traction: float, f_roll: float, f_air: float, f_grade: float, t_cl: float,
        slip_w: float,
    ) -> tuple[float, ...]:
        d = self.dt
        o = self.last_out
        gb = self.gearbox
        mode = o.mode.value if o is not None else HevMode.STANDBY.value
        reasons = int(o.reasons) if o is not None else 0
        act = self.clutches[gb.active]
        soc = self.battery.soc if self.battery is not None else 0.0
        th = self.thermal
        if th is not None:
            eng = th.engine
            t_cool, t_oil, t_fr = eng.coolant_temp_k, eng.oil_temp_k, th.friction_nm
            t_cat, cat_on = th.catalyst.temp_k, 1.0 if th.catalyst_heating else 0.0
        else:
            t_cool = t_oil = t_fr = t_cat = cat_on = _NAN
        t_gb = self.gearbox_oil.temp_k if self.gearbox_oil is not None else _NAN
        return (
            self.t_s,
            self.v_target,
            d.v,
            self.distance_m,
            d.a_mps2,
            self.cycle.grade_at(self.t_s),
            self.driver.pedal_accel,
            self.driver.pedal_brake,
            f_traction,
            d.f_brake_applied_n,
            f_roll,
            f_air,
            f_grade,
            float(gb.gear),
            float(gb.phase.value),
            float(mode),
            float(reasons),
            float(clutch_state(self.k0).value) if self.hybrid else 2.0,
            float(clutch_state(act).value),
            1.0 if self.ice.fuel_rate_kg_s > 0.0 else 0.0,
            d.w_ice,
            self.ice.torque_nm,
            o.t_ice_target_nm if o is not None else 0.0,
            self.ice.fuel_rate_kg_s,
            self.fuel_kg,
            d.w_em,
            self.t_em_nm,
            self.p_em_el_w,
            self.p_bus_w,
            soc,
            d.k0.torque_nm if self.hybrid else self.ice.torque_nm,
            t_cl,
            d.f_gbloss_applied_n * d.v_mean,
            slip_w,
            t_cool,
            t_oil,
            t_fr,
            t_cat,
            cat_on,
            t_gb,
        )
