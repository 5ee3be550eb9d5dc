"""A control schedule the P2's HEV-ECU follows instead of its own decisions (pure).

The dynamic programming of ``offline/dp.py`` decides, for each of its time steps, the gear,
whether the ICE runs, and its torque. Replayed through the forward model (driver, clutches,
ICE starts, gear shifts at dt 1 ms), the DP's fuel is checked against a model that has what
the DP leaves out. With a schedule the ECU runs the ICE in the steps it names (and where the
EM alone cannot carry the demand, as always), asks the ICE for the scheduled torque and lets
the EM carry the rest; the gearbox takes the scheduled gear. A start takes time (the EM
cranks the ICE through the slipping K0 and the fired ICE is brought to the EM's speed), so a
stopped ICE is started ``start_lead_s`` before the step that has it on, with that step's
torque once it runs. Braking and standstill are the ECU's own (the DP brakes with the same
recuperation rule).
"""

from __future__ import annotations


class ControlSchedule:
    """The decisions of each step of ``dt_s``: ``gear`` (0: none, the gearbox's own
    choice), ``ice_on``, ``t_ice_nm`` (ICE torque at the crank). Its clock starts at 0 and is
    advanced by the ECU; past the end the last step holds."""

    __slots__ = ("dt_s", "gear", "ice_on", "t_ice_nm", "start_lead_s", "steps", "k", "k_ahead")

    def __init__(self, dt_s: float, gear: list[int], ice_on: list[bool],
                 t_ice_nm: list[float], start_lead_s: float = 0.5) -> None:
        if not dt_s > 0.0:
            raise ValueError(f"control schedule: dt_s must be > 0, got {dt_s}")
        n = len(gear)
        if n == 0 or len(ice_on) != n or len(t_ice_nm) != n:
            raise ValueError("control schedule: gear, ice_on and t_ice_nm need the same "
                             f"length (>= 1), got {len(gear)}, {len(ice_on)}, {len(t_ice_nm)}")
        if not 0.0 <= start_lead_s < dt_s:
            raise ValueError(f"control schedule: start_lead_s must be in [0, dt_s), got "
                             f"{start_lead_s}")
        if any(g < 0 for g in gear):
            raise ValueError("control schedule: a gear below 0")
        self.dt_s = dt_s
        self.gear = gear
        self.ice_on = ice_on
        self.t_ice_nm = t_ice_nm
        self.start_lead_s = start_lead_s
        self.steps = 0  # model steps taken (the clock: steps x the model's dt)
        self.k = 0
        self.k_ahead = 0  # the step start_lead_s from now

    def advance(self, dt_s: float) -> None:
        """The step of the schedule now (``k``) and ``start_lead_s`` ahead (``k_ahead``),
        then the clock moves on by the model's ``dt_s``."""
        t = self.steps * dt_s
        n = len(self.gear)
        k = int(t / self.dt_s + 1e-6)  # + 1 us: no float rounding below k
        self.k = k if k < n else n - 1
        k = int((t + self.start_lead_s) / self.dt_s + 1e-6)
        self.k_ahead = k if k < n else n - 1
        self.steps += 1

    def ice_wanted(self) -> bool:
        """The ICE on now, or (started) for the step ahead."""
        return self.ice_on[self.k] or self.ice_on[self.k_ahead]

    def ice_torque_nm(self) -> float:
        """The torque of the step now, or while it is off the coming step's."""
        return self.t_ice_nm[self.k] if self.ice_on[self.k] else self.t_ice_nm[self.k_ahead]
