"""The offline runner as a user calls it: ``python -m realtime_worker simulate``."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pyarrow.parquet as pq
import pytest

from realtime_worker.model.simulation import CHANNELS

ROOT = Path(__file__).resolve().parents[2]
REQUIRED = (
    "distance_km fuel_l_per_100km fuel_l_per_100km_soc_corrected co2_g_per_km soc_start soc_end "
    "electric_energy_kwh mode_time_share ice_starts speed_error_max_kmh speed_error_rms_kmh "
    "trace_violation_share energy_balance_residual_share wheel_energy_pos_j wheel_energy_neg_j "
    "wall_time_s realtime_factor"
).split()
COLUMNS = (
    "time_s speed_target_mps speed_mps distance_m pedal_accel pedal_brake traction_force_n "
    "brake_force_n f_roll_n f_air_n f_grade_n gear hev_mode k0_state k2_state ice_on "
    "ice_speed_rad_s ice_torque_nm fuel_rate_kg_s em_speed_rad_s em_torque_nm em_power_el_w "
    "battery_power_w soc"
).split()


def _run(*args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, "-m", "realtime_worker", "simulate", *args],
                          cwd=ROOT, capture_output=True, text=True, timeout=600)


def test_simulate_writes_summary_timeseries_and_plots(tmp_path: Path) -> None:
    csv = tmp_path / "short.csv"
    csv.write_text("time_s,speed_kmh\n" + "".join(
        f"{t},{v}\n" for t, v in [(0, 0), (2, 0), (12, 40), (22, 40), (30, 0), (32, 0)]))
    out = tmp_path / "out"
    r = _run("--cycle", str(csv), "--out", str(out), "--quiet")
    assert r.returncode == 0, r.stderr
    s = json.loads((out / "summary.json").read_text())
    for k in REQUIRED:
        assert k in s, k
    assert abs(s["distance_km"] - 0.2111) < 0.002  # trapezoid of the trace: 211.1 m
    assert "comparison" in s and (out / "twin_summary.json").exists()
    t = pq.read_table(out / "timeseries.parquet")
    for c in COLUMNS:
        assert c in t.column_names, c
    assert t.num_rows == 32 * 100 + 1  # 100 Hz output rate, documented
    assert len(t.column_names) == len(CHANNELS) + 1  # + hev_mode_name
    for png in ("fig7_trace.png", "fig5_ice_operating_points.png"):
        assert (out / png).stat().st_size > 10_000
    assert "fuel" in r.stdout and "SOC" in r.stdout


def test_simulate_refuses_a_bad_cycle_file_with_the_line(tmp_path: Path) -> None:
    csv = tmp_path / "bad.csv"
    csv.write_text("time_s,speed_kmh\n0,0\n1,-5\n")
    r = _run("--cycle", str(csv), "--out", str(tmp_path / "o"), "--quiet")
    assert r.returncode == 2
    assert "line 3" in r.stderr and "negative" in r.stderr.lower()
    assert "Traceback" not in r.stderr


def test_simulate_refuses_a_bad_vehicle_file(tmp_path: Path) -> None:
    v = tmp_path / "v.yaml"
    v.write_text("name: x\n")
    r = _run("--vehicle", str(v), "--cycle", "nedc", "--out", str(tmp_path / "o"), "--quiet")
    assert r.returncode == 2 and "invalid vehicle config" in r.stderr


def test_simulate_takes_a_vehicle_name_and_lists_the_known_ones(tmp_path: Path) -> None:
    r = _run("--vehicle", "no_such_car", "--cycle", "nedc", "--out", str(tmp_path / "o"),
             "--quiet")
    assert r.returncode == 2 and "golf_tsi_conventional" in r.stderr, r.stderr
    assert "Traceback" not in r.stderr
    csv = tmp_path / "short.csv"
    csv.write_text("time_s,speed_kmh\n0,0\n5,20\n10,0\n")
    r = _run("--vehicle", "golf_tsi_conventional", "--cycle", str(csv), "--out",
             str(tmp_path / "o"), "--quiet", "--no-plots", "--no-compare")
    assert r.returncode == 0, r.stderr
    assert json.loads((tmp_path / "o" / "summary.json").read_text())["topology"] == \
        "conventional"


def test_spec_flags_are_made_from_the_runspec_fields() -> None:
    """One flag per RunSpec field the offline runner uses, with the field's choices and help."""
    import argparse

    from realtime_worker.__main__ import NOT_OFFLINE, add_spec_flags
    from realtime_worker.contract import IceModel, RunSpec

    ap = argparse.ArgumentParser()
    add_spec_flags(ap)
    flags = {a.dest: a for a in ap._actions if a.dest != "help"}
    assert set(flags) == set(RunSpec.model_fields) - set(NOT_OFFLINE)
    assert flags["ice_model"].choices == [m.value for m in IceModel]
    assert flags["start_temp_c"].type is float and flags["cycle"].required
    assert flags["hot_start"].option_strings == ["--hot-start", "--hot"]
    assert flags["start_temp_c"].help == RunSpec.model_fields["start_temp_c"].description


def test_simulate_runs_a_spec_from_flags_and_names_the_flag_in_errors(tmp_path: Path) -> None:
    out = tmp_path / "o"
    r = _run("--cycle", "nedc@0:30", "--ice-model", "thermal", "--start-temp-c", "5",
             "--params", "soc_edrive_min=0.6", "--dt", "0.01", "--out", str(out), "--quiet",
             "--no-plots", "--no-compare")
    assert r.returncode == 0, r.stderr
    s = json.loads((out / "summary.json").read_text())
    assert (s["cycle"], s["ice_model"], s["duration_s"]) == ("nedc@0:30", "thermal", 30.0)
    assert s["coolant_temp_end_c"] == pytest.approx(5.0, abs=5.0)  # 30 s from a 5 degC soak
    for args, text in (
            (["--ice", "thermal", "--start-temp-c", "200"],
             "--start-temp-c: Input should be less than or equal to 120"),
            (["--ice", "thermal", "--hot", "--start-temp-c", "5"],
             "--start-temp-c applies only with --hot-start=false (got --hot-start=true)"),
            (["--params", "no_such_param=1"], "params: no_such_param: unknown"),
            (["--params", "soc_edrive_min"], "give NAME=VALUE")):
        r = _run("--cycle", "nedc@0:5", "--out", str(tmp_path / "bad"), "--quiet", *args)
        assert r.returncode == 2 and text in r.stderr, (args, r.stderr)
        assert "Traceback" not in r.stderr and not (tmp_path / "bad").exists()


def test_compare_writes_one_fig5_of_every_topology_and_a_table(tmp_path: Path) -> None:
    """``compare``: the four topologies on one cycle slice (the first ECE cycle and the
    start of the second, 0-250 s), one PNG with a panel per vehicle (2 x 2) and one table;
    a vehicle it does not know is refused by name, without a traceback."""
    from PIL import Image

    out = tmp_path / "cmp"
    r = subprocess.run([sys.executable, "-m", "realtime_worker", "compare", "--cycle",
                        "nedc@0:250", "--out", str(out), "--quiet"],
                       cwd=ROOT, capture_output=True, text=True, timeout=600)
    assert r.returncode == 0, r.stderr
    table = json.loads((out / "compare.json").read_text())
    assert [row["topology"] for row in table] == ["conventional", "parallel_p2",
                                                  "power_split", "series"]
    for row in table:
        assert row["trace_violation_share"] == 0.0, row
        assert abs(row["energy_balance_residual_share"]) < 1e-6, row
    md = (out / "compare.md").read_text()
    rows = [line for line in md.splitlines() if line.startswith("| ")]
    assert len(rows) == 5 and "qashqai_epower_series" in rows[4]  # header + 4 vehicles
    w, h = Image.open(out / "fig5_topologies.png").size
    assert w == pytest.approx(12 * 90, abs=40) and h == pytest.approx(2 * 5.2 * 90, abs=40)
    r = subprocess.run([sys.executable, "-m", "realtime_worker", "compare", "--cycle", "nedc",
                        "--vehicles", "no_such_car", "--out", str(out), "--quiet"],
                       cwd=ROOT, capture_output=True, text=True, timeout=600)
    assert r.returncode == 2 and "no_such_car" in r.stderr and "Traceback" not in r.stderr
