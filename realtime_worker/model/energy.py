"""Energy account of a run [J] (pure): every flow the step books, and the residual.

The drivetrain integrates with mean speeds, so the terms below close to rounding error
(``residual``); a residual points to a bookkeeping bug, not to the integrator.
"""

from __future__ import annotations

# A step ending within this of a whole second closes that second's wheel-work bin
BIN_EDGE_TOL_S = 1e-9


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
        # conventional only: work the (12 V) starter motor puts into the crank while cranking
        "starter",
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
    starter: float

    def __init__(self) -> None:
        # each term by name (a class compiled by mypyc has no __slots__ to iterate)
        self.fuel = self.ice_work = self.em_work = self.em_el = 0.0
        self.battery_loss = self.aux = self.gearbox_loss = self.clutch_loss = 0.0
        self.brake = self.roll = self.air = self.grade = 0.0
        self.ke_start = self.ke_end = self.bat_start = self.bat_end = 0.0
        self.wheel_pos = self.wheel_neg = self._wheel_bin = 0.0
        self.ice_friction_extra = self.starter = 0.0
        self._bin_end_s = 1.0

    def ice_loss(self) -> float:
        return self.fuel - self.ice_work

    def em_loss(self) -> float:
        return self.em_el - self.em_work

    def residual(self) -> float:
        """Fuel + battery energy + starter work in - (wheel-side uses + every loss + stored
        kinetic energy)."""
        e_in = self.fuel + (self.bat_start - self.bat_end) + self.starter
        e_out = (
            self.ice_loss() + self.em_loss() + self.battery_loss + self.aux + self.gearbox_loss
            + self.clutch_loss + self.brake + self.roll + self.air + self.grade
            + (self.ke_end - self.ke_start)
        )
        return e_in - e_out

    def add_wheel_work(self, work_j: float, t_s: float) -> None:
        """Wheel work of the step that ends at ``t_s``, summed per second of model time into
        positive (driving) and negative (braking) work."""
        self._wheel_bin += work_j
        if t_s >= self._bin_end_s - BIN_EDGE_TOL_S:
            if self._wheel_bin >= 0.0:
                self.wheel_pos += self._wheel_bin
            else:
                self.wheel_neg += self._wheel_bin
            self._wheel_bin = 0.0
            self._bin_end_s += 1.0
