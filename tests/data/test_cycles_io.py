"""Cycle CSV loading: built-in cycles against published figures, bad files refused by line."""

from __future__ import annotations

import json
import math
from pathlib import Path

import pytest

from realtime_worker.io.cycle_files import (
    CYCLES_DIR,
    MAX_ERRORS,
    CycleFileError,
    builtin_cycles,
    cycle_stats,
    load_cycle,
    load_cycle_csv,
)
from realtime_worker.model.cycles import CycleError

REF = json.loads((CYCLES_DIR / "cycle_stats.json").read_text())

# Published regulation / agency figures (cycles/PROVENANCE.md): duration s, km, vmax km/h.
# NEDC: UN R83 1180 s; the trapezoid of the regulation table gives 11.013 km (R83 states
# 11.007 km, the sum of rounded phase lengths), vmax 120 km/h. WLTC 3b: GTR 15, 1800 s,
# 23.266 km, 131.3 km/h. UDDS 1369 s 11.99 km; HWFET 765 s 16.51 km; FTP-75 1874 s 17.77 km.
PUBLISHED = {
    "nedc": (1180.0, 11.013, 120.0),
    "wltc_class3b": (1800.0, 23.266, 131.3),
    "udds": (1369.0, 11.99, 91.25),
    "hwfet": (765.0, 16.51, 96.4),
    "ftp75": (1874.0, 17.77, 91.25),
    "us06": (600.0, 12.89, 129.2),
}


def test_builtin_names() -> None:
    names = set(builtin_cycles())
    assert {"nedc", "wltc_class3b", "wltc_class3a", "udds", "ftp75", "hwfet", "us06"} <= names
    assert names == set(REF), "every built-in cycle has its statistics in cycle_stats.json"


@pytest.mark.parametrize("name", sorted(builtin_cycles()))
def test_builtin_matches_cycle_stats_json(name: str) -> None:
    c = load_cycle(name)
    s = cycle_stats(c)
    r = REF[name]["stats"]
    assert len(c.time_s) == r["n_samples"]
    for key in ("duration_s", "distance_km", "v_max_kmh", "v_mean_kmh", "idle_frac"):
        assert s[key] == pytest.approx(r[key], rel=1e-5), key
    # accelerations are slopes of km/h values stored with 4-5 decimals
    assert s["a_max_mps2"] == pytest.approx(r["a_max_mps2"], abs=1e-4)
    assert s["a_min_mps2"] == pytest.approx(r["a_min_mps2"], abs=1e-4)


@pytest.mark.parametrize("name", sorted(PUBLISHED))
def test_builtin_matches_published_figures(name: str) -> None:
    dur, km, vmax = PUBLISHED[name]
    s = cycle_stats(load_cycle(name))
    assert s["duration_s"] == dur
    assert s["distance_km"] == pytest.approx(km, abs=0.006)
    assert s["v_max_kmh"] == pytest.approx(vmax, abs=0.06)


def test_nedc_phases_by_slicing() -> None:
    nedc = load_cycle("nedc")
    eudc = nedc.slice(780.0, 1180.0)
    s = cycle_stats(eudc)
    assert s["duration_s"] == 400.0
    assert s["distance_km"] == pytest.approx(6.955, abs=0.001)  # UN R83: EUDC 6.955 km
    ece = cycle_stats(nedc.slice(0.0, 195.0))
    assert ece["distance_km"] == pytest.approx(1.013, abs=0.002)  # UN R83: 1.013 km


def test_hand_computed_stats() -> None:
    c = load_cycle_csv("time_s,speed_kmh\n0,0\n10,36\n20,36\n30,0\n")
    s = cycle_stats(c)
    # trapezoid: 0.5*10*10 + 10*10 + 0.5*10*10 = 200 m
    assert s["distance_km"] == pytest.approx(0.2)
    assert s["v_mean_kmh"] == pytest.approx(0.2 / (30 / 3600))
    assert s["a_max_mps2"] == pytest.approx(1.0) and s["a_min_mps2"] == pytest.approx(-1.0)
    assert s["idle_frac"] == pytest.approx(0.5)


def test_grade_column_and_aliases(tmp_path: Path) -> None:
    for col in ("grade_pct", "grade_percent"):
        c = load_cycle_csv(f"time_s,speed_kmh,{col}\n0,0,0\n1,3.6,10\n")
        assert c.grade_rad is not None
        assert c.grade_at(1.0) == pytest.approx(math.atan(0.10))
        assert c.speed_at(1.0) == pytest.approx(1.0)
    p = tmp_path / "my_trip.csv"
    p.write_text("# a comment\nspeed_kmh,time_s\n\n0,0\n7.2,2\n")  # any column order
    c = load_cycle(p)
    assert c.name == "my_trip" and c.speed_at(2.0) == pytest.approx(2.0)


def errors_of(text: str) -> list[tuple[int, str]]:
    with pytest.raises(CycleFileError) as ei:
        load_cycle_csv(text)
    return ei.value.errors


GOOD_HEAD = "time_s,speed_kmh\n"


@pytest.mark.parametrize(
    ("text", "line", "fragment"),
    [
        ("\n\n", 1, "file is empty"),
        ("# only a comment\n", 1, "file is empty"),
        ("time,speed\n0,0\n1,1\n", 1, "missing column(s) time_s, speed_kmh"),
        ("time_s,speed_kmh,rpm\n0,0,0\n1,1,1\n", 1, "unknown column(s) rpm"),
        ("time_s,speed_kmh,time_s\n0,0,0\n1,1,1\n", 1, "duplicate column(s) time_s"),
        ("time_s,speed_kmh,grade_pct,grade_percent\n0,0,0,0\n", 1, "grade_pct or grade_percent"),
        (GOOD_HEAD + "0,0\n", 1, "too few data rows: 1"),
        (GOOD_HEAD + "0,0\n1,abc\n2,0\n", 3, "speed_kmh: 'abc' is not a number"),
        (GOOD_HEAD + "0,0\n1,nan\n2,0\n", 3, "not a finite number"),
        (GOOD_HEAD + "0,0\n1,inf\n2,0\n", 3, "not a finite number"),
        (GOOD_HEAD + "0,0\n1,-3\n2,0\n", 3, "speed_kmh is negative (-3)"),
        (GOOD_HEAD + "0,0\n1,1\n1,2\n", 4, "time repeated: 1 s after 1 s (line 3)"),
        (GOOD_HEAD + "0,0\n2,1\n1,2\n", 4, "time goes backwards: 1 s after 2 s (line 3)"),
        (GOOD_HEAD + "0,0\n1,36\n", 3, "impossible acceleration 10.00 m/s^2 from line 2"),
        (GOOD_HEAD + "0,50\n1,20\n", 3, "impossible acceleration -8.33 m/s^2"),
        (GOOD_HEAD + "5,0\n6,1\n", 2, "time must start at 0 s, first time is 5 s"),
        (GOOD_HEAD + "0,0\n1,1,1\n2,0\n", 3, "expected 2 values (time_s,speed_kmh), got 3"),
        (GOOD_HEAD + "0,0\n86401,0\n", 3, "beyond the 86400 s (24 h) limit"),
        ("time_s,speed_kmh,grade_pct\n0,0,0\n1,1,55\n", 3, "|grade| 55 % exceeds 40 %"),
    ],
)
def test_bad_file_gives_line_and_problem(text: str, line: int, fragment: str) -> None:
    errs = errors_of(text)
    assert (line, fragment) in [(ln, m) for ln, m in errs] or any(
        ln == line and fragment in m for ln, m in errs
    ), errs


def test_all_errors_collected_and_message_names_file(tmp_path: Path) -> None:
    p = tmp_path / "bad.csv"
    p.write_text(GOOD_HEAD + "0,0\n1,x\n2,-1\n2,3\n4,200\n")
    with pytest.raises(CycleFileError) as ei:
        load_cycle_csv(p)
    lines = [ln for ln, _ in ei.value.errors]
    assert lines == [3, 4, 5, 6]
    msg = str(ei.value)
    assert f"{p} line 3: speed_kmh: the value is not a number" in msg  # a file: not quoted
    assert f"{p} line 6: impossible acceleration" in msg


def test_error_list_is_capped() -> None:
    text = GOOD_HEAD + "0,0\n" + "".join(f"{i},x\n" for i in range(1, 200))
    with pytest.raises(CycleFileError) as ei:
        load_cycle_csv(text)
    assert len(ei.value.errors) == MAX_ERRORS and ei.value.truncated
    assert "stopped after" in str(ei.value)


def test_one_bad_time_does_not_cascade() -> None:
    errs = errors_of(GOOD_HEAD + "0,0\n1,0\n5,0\n2,0\n3,0\n6,0\n")
    assert [ln for ln, _ in errs] == [5, 6]  # 2 and 3 s come after 5 s: both reported


def test_unknown_name_and_missing_file(tmp_path: Path) -> None:
    with pytest.raises(CycleError, match="unknown cycle 'nedcc'.*nedc"):
        load_cycle("nedcc")
    with pytest.raises(CycleFileError, match="cannot read file"):
        load_cycle(tmp_path / "nope.csv")
    p = tmp_path / "latin1.csv"
    p.write_bytes(b"time_s,speed_kmh\n0,0\n1,\xe9\n")
    with pytest.raises(CycleFileError, match="not UTF-8"):
        load_cycle_csv(p)


def test_windows_file_with_bom_crlf_and_spaces(tmp_path: Path) -> None:
    p = tmp_path / "win.csv"
    p.write_bytes("\ufeff Time_s , Speed_kmh \r\n0,0\r\n1, 3.6\r\n2,7.2\r\n".encode())
    c = load_cycle_csv(p)
    assert c.time_s == [0.0, 1.0, 2.0] and c.speed_at(2.0) == pytest.approx(2.0)


def test_empty_cell_is_reported() -> None:
    errs = errors_of(GOOD_HEAD + "0,0\n1,\n2,0\n")
    assert errs == [(3, "speed_kmh: '' is not a number")]
