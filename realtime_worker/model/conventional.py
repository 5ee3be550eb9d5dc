"""The conventional twin of a hybrid: ICE - driving clutch(es) - gearbox - axle, no EM.

The same clutched driveline as the P2 (``powertrain.ClutchedDriveline``) with K0 a rigid,
always locked joint and only the gearbox input shaft on the EM's place; the ICE always runs,
the brakes are friction brakes only (``hev_ecu.ConventionalEcu``). The offline runner compares
every hybrid run with this twin.
"""

from __future__ import annotations

import math

from realtime_worker.model.channels import Sample
from realtime_worker.model.clutch import ClutchState
from realtime_worker.model.drivetrain import Coupling
from realtime_worker.model.gearbox_oil import GearboxOilSetup
from realtime_worker.model.hev_ecu import ConventionalEcu, EcuOutput
from realtime_worker.model.ice import Ice, IceState
from realtime_worker.model.params import VehicleParams
from realtime_worker.model.powertrain import ClutchedDriveline

# gearbox input shaft and clutch drums: the inertia on the EM's place of the P2
INPUT_SHAFT_INERTIA_KG_M2 = 0.02


class Conventional(ClutchedDriveline):
    """Conventional vehicle: starts idling with the driving clutch open."""

    __slots__ = ("ecu",)

    def __init__(self, vp: VehicleParams, ice: Ice, gearbox_oil: GearboxOilSetup | None
                 ) -> None:
        super().__init__(vp, ice, Coupling(1.0, math.inf, True), INPUT_SHAFT_INERTIA_KG_M2,
                         gearbox_oil)
        ice.state = IceState.RUNNING
        assert vp.gearbox is not None  # ClutchedDriveline checked it
        self.ecu = ConventionalEcu(vp.ice.inertia_kg_m2 + INPUT_SHAFT_INERTIA_KG_M2,
                                   vp.gearbox.sync_tau_s)
        d = self.drive
        d.w_ice = vp.ice.idle_speed_rad_s
        d.w_em = vp.ice.idle_speed_rad_s
        self.clutches[0].locked = False
        self.clutches[0].capacity_nm = 0.0

    def limits(self, v_mps: float) -> tuple[float, float]:
        return self._limits(0.0, v_mps)

    def control(self, dt_s: float, v_mps: float, f_drive_dem_n: float, f_brake_dem_n: float,
                safe_stop: bool) -> EcuOutput:
        o = self.ecu.step(v_mps, f_drive_dem_n, f_brake_dem_n, self.k_active, self.ice,
                          self.drive.w_em, self.gearbox.sync_target_rad_s)
        if safe_stop:  # pedal 0 already; ICE off, driveline open
            o.t_em_nm = 0.0
            o.ice_enable = False
            o.open_driveline = True
            o.f_brake_friction_n = f_brake_dem_n
        self.last_out = o
        return o

    def actuate(self, dt_s: float, v_mps: float, pedal_accel: float, safe_stop: bool) -> None:
        o = self.last_out
        assert o is not None
        self._shift(dt_s, v_mps, pedal_accel, o)
        if safe_stop:
            self._open_clutches()

    def write_fixed(self, row: Sample) -> None:
        ClutchedDriveline.write_fixed(self, row)
        row.k0_state = float(ClutchState.LOCKED.value)  # the rigid joint
        row.em_power_el_w = 0.0  # no EM, no battery
        row.battery_power_w = 0.0
        row.soc = 0.0

    def write(self, row: Sample) -> None:
        ClutchedDriveline.write(self, row)
        row.k0_torque_nm = self.ice.torque_nm
