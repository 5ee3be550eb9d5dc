"""PNG plots of an offline run: the paper's Fig. 7 trace and Fig. 5 operating points."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from realtime_worker.contract.units import KMH_PER_MPS, RPM_PER_RAD_S  # noqa: E402
from realtime_worker.model.hev_ecu import HevMode  # noqa: E402
from realtime_worker.model.ice_lines import bsfc_g_kwh, optimal_line  # noqa: E402
from realtime_worker.model.params import VehicleParams  # noqa: E402
from realtime_worker.model.simulation import CHANNEL_INDEX  # noqa: E402


def _col(rows: list[tuple[float, ...]], name: str) -> np.ndarray:
    j = CHANNEL_INDEX[name]
    return np.fromiter((r[j] for r in rows), dtype=float, count=len(rows))


def fig7_trace(path: Path, rows: list[tuple[float, ...]], summary: dict[str, Any]) -> None:
    t = _col(rows, "time_s")
    fig, ax = plt.subplots(5, 1, figsize=(12, 10), sharex=True,
                           gridspec_kw={"height_ratios": [3, 1, 2, 1.3, 1.6]})
    ax[0].plot(t, _col(rows, "speed_target_mps") * KMH_PER_MPS, "k--", lw=1, label="target")
    ax[0].plot(t, _col(rows, "speed_mps") * KMH_PER_MPS, "tab:blue", lw=1.2, label="vehicle")
    ax[0].set_ylabel("speed [km/h]")
    ax[0].legend(loc="upper left")
    soc = (f", SOC {summary['soc_start']:.3f} -> {summary['soc_end']:.3f}"
           if summary.get("soc_start") is not None else "")  # no battery: no SOC
    ax[0].set_title(f"{summary['vehicle']} on {summary['cycle']}: "
                    f"{summary['fuel_l_per_100km']:.2f} l/100km{soc}")
    ax[1].step(t, _col(rows, "gear"), "tab:gray", where="post")
    ax[1].set_ylabel("gear")
    ax[2].plot(t, _col(rows, "ice_torque_nm"), "tab:red", lw=1, label="ICE")
    ax[2].plot(t, _col(rows, "em_torque_nm"), "tab:green", lw=1, label="EM")
    ax[2].axhline(0, color="k", lw=0.5)
    ax[2].set_ylabel("torque [N m]")
    ax[2].legend(loc="upper left")
    ax[3].plot(t, _col(rows, "soc") * 100, "tab:purple")
    ax[3].set_ylabel("SOC [%]")
    modes = list(HevMode)
    ax[4].step(t, _col(rows, "hev_mode"), "tab:orange", where="post")
    ax[4].set_yticks([m.value for m in modes], [m.name.lower() for m in modes], fontsize=7)
    ax[4].set_ylabel("mode")
    ax[4].set_xlabel("time [s]")
    for a in ax:
        a.grid(alpha=0.3)
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)


def fig5_operating_points(
    path: Path, runs: list[tuple[VehicleParams, dict[str, Any], list[tuple[float, ...]]]],
    title: str | None = None, labels: list[str] | None = None,
) -> None:
    """Paper Fig. 5: the ICE operating points (fuelled samples) of each run on its own ICE's
    BSFC map, with the full load and the optimal (lowest-BSFC) operating line; each panel
    names the run (``labels``, default its vehicle and topology), its time-weighted mean BSFC
    and its excess over the line. Up to 3 panels in a row, more in rows of 2."""
    cols = len(runs) if len(runs) <= 3 else 2
    nrows = -(-len(runs) // cols)
    fig, axes = plt.subplots(nrows, cols, figsize=(6.0 * cols, 5.2 * nrows), squeeze=False)
    flat = list(axes.flat)
    for ax in flat[len(runs):]:
        ax.set_visible(False)
    names = labels or [f"{vp.name} ({vp.topology.value})" for vp, _, _ in runs]
    for ax, (vp, summary, rows), name in zip(flat, runs, names, strict=False):
        ice = vp.ice
        w_fl = np.linspace(ice.idle_speed_rad_s, ice.max_speed_rad_s, 120)
        t_fl = np.array([ice.full_load(w) for w in w_fl])
        t_grid = np.linspace(5.0, float(t_fl.max()), 80)
        z = np.array([[bsfc_g_kwh(ice, w, t) if t <= ice.full_load(w) * 1.001 else np.nan
                       for w in w_fl] for t in t_grid])
        cs = ax.contour(w_fl * RPM_PER_RAD_S, t_grid, z,
                        levels=[220, 230, 240, 250, 260, 280, 300, 350, 400, 500],
                        colors="0.5", linewidths=0.7)
        ax.clabel(cs, fontsize=7, fmt="%d")
        ax.plot(w_fl * RPM_PER_RAD_S, t_fl, "k", lw=1.5, label="full load")
        line = optimal_line(ice)
        ax.plot([w * RPM_PER_RAD_S for _, w, _ in line], [t for _, _, t in line], "b--", lw=1.4,
                label="optimal operating line")
        on = _col(rows, "ice_on") > 0.5
        ax.scatter(_col(rows, "ice_speed_rad_s")[on] * RPM_PER_RAD_S,
                   _col(rows, "ice_torque_nm")[on], s=3, alpha=0.25, color="tab:red",
                   label="operating points (100 Hz)")
        mean = summary.get("ice_bsfc_time_mean_g_kwh")
        shown = f"{mean:.0f} g/kWh" if mean is not None else "-"
        excess = summary.get("ice_bsfc_excess_over_line_share")
        if excess is not None:
            shown += f", {excess:+.1%} over the line"
        ax.set_title(f"{name}: {summary['fuel_l_per_100km']:.2f} l/100 km\nmean BSFC {shown}",
                     fontsize=10)
        ax.set_xlabel("engine speed [rpm]")
        ax.set_ylabel("effective torque [N m]")
        ax.set_xlim(500, ice.max_speed_rad_s * RPM_PER_RAD_S * 1.02)
        ax.set_ylim(-20, float(t_fl.max()) * 1.08)
        ax.grid(alpha=0.3)
        ax.legend(loc="lower right", fontsize=8)
    if title:
        fig.suptitle(title)
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)
