"""BSFC and the ICE's optimal operating line from its maps (pure).

The optimal line is, for each brake power, the speed and torque with the lowest fuel rate
(lowest BSFC) within the full load: where a speed-shifting powertrain (power split, series)
keeps its ICE, and the reference Fig. 5 of the paper draws the operating points against.
"""

from __future__ import annotations

from realtime_worker.model.params import IceParams

G_KWH_PER_KG_J = 3.6e9  # BSFC in g/kWh from kg of fuel per J of work
LINE_SPEED_POINTS = 200  # speed grid of the line search, idle .. max speed
LINE_MIN_POWER_W = 2e3  # the line starts here (near zero power every speed is poor)


def bsfc_g_kwh(p: IceParams, w_rad_s: float, t_nm: float) -> float:
    """Brake-specific fuel consumption at a positive-power operating point."""
    return p.fuel_rate(w_rad_s, t_nm) / (t_nm * w_rad_s) * G_KWH_PER_KG_J


def optimal_line(p: IceParams, n_powers: int = 40) -> list[tuple[float, float, float]]:
    """(power W, speed rad/s, torque N m) of the lowest-BSFC point for ``n_powers`` power
    levels from LINE_MIN_POWER_W to the ICE's peak power."""
    dw = (p.max_speed_rad_s - p.idle_speed_rad_s) / (LINE_SPEED_POINTS - 1)
    speeds = [p.idle_speed_rad_s + i * dw for i in range(LINE_SPEED_POINTS)]
    p_max = max(p.full_load(w) * w for w in speeds)
    line = []
    for k in range(n_powers):
        power = LINE_MIN_POWER_W + (p_max - LINE_MIN_POWER_W) * k / (n_powers - 1)
        best: tuple[float, float, float] | None = None
        for w in speeds:
            t = power / w
            if t > p.full_load(w):
                continue
            fuel = p.fuel_rate(w, t)
            if best is None or fuel < best[0]:
                best = (fuel, w, t)
        if best is not None:
            line.append((power, best[1], best[2]))
    return line
