"""Map-file loader: good files become tables, bad files are refused with clear messages."""

from __future__ import annotations

from pathlib import Path

import pytest

from realtime_worker.io.map_files import MapFileError, load_map_set, load_table, read_map_file
from realtime_worker.model.maps import Extrapolation, Table1D, Table2D

GOOD_1D = """\
name: demo
description: d
provenance: p
extrapolation: clamp
axes:
  speed_rad_s: [0, 100, 200]
value_name: torque_nm
values: [10, 20, 30]
"""

GOOD_2D = """\
name: demo2
description: d
provenance: p
extrapolation: linear
axes:
  speed_rad_s: [0, 100]
  torque_nm: [0, 10, 20]
value_name: torque_nm
values:
  - [0, 1, 2]
  - [10, 11, 12]
"""


def write(tmp_path: Path, text: str, name: str = "m.yaml") -> Path:
    p = tmp_path / name
    p.write_text(text)
    return p


def test_good_files(tmp_path: Path) -> None:
    t = load_table(write(tmp_path, GOOD_1D))
    assert isinstance(t, Table1D) and t(50.0) == pytest.approx(15.0) and t(1e9) == 30.0
    t2 = load_table(write(tmp_path, GOOD_2D, "b.yaml"))
    assert isinstance(t2, Table2D)
    assert t2(50.0, 5.0) == pytest.approx(0.5 * (0.5 + 10.5))  # bilinear by hand: 5.5
    assert t2.extrapolation is Extrapolation.LINEAR
    assert t2(200.0, 0.0) == pytest.approx(20.0)  # linear extension of the edge segment
    m = read_map_file(tmp_path / "b.yaml")
    assert m.axis_names == ["speed_rad_s", "torque_nm"] and m.value_name == "torque_nm"
    maps = load_map_set(tmp_path)
    assert set(maps) == {"m", "b"}


@pytest.mark.parametrize(
    ("old", "new", "fragment"),
    [
        ("name: demo\n", "name: demo\ncolour: red\n", "colour: unknown key"),
        ("provenance: p\n", "", "provenance: missing key"),
        ("values: [10, 20, 30]", "values: [10, 20]", "values: 2 values for 3 points"),
        ("[0, 100, 200]", "[0, 200, 100]",
         "m.yaml: axis 'speed_rad_s' must be strictly increasing: point 2 (100.0) <= point 1"),
        ("[0, 100, 200]", "[0, 100, 100]", "strictly increasing"),
        ("values: [10, 20, 30]", "values: [10, .nan, 30]", "values: NaN or infinite"),
        ("[0, 100, 200]", "[0, .inf, 200]", "axes: NaN or infinite"),
        ("extrapolation: clamp", "extrapolation: nearest", "extrapolation: Input should be"),
        ("speed_rad_s:", "speed_rpm:", "axis name 'speed_rpm' carries no SI unit"),
        ("value_name: torque_nm", "value_name: torque", "value name 'torque' carries no SI"),
        ("[0, 100, 200]", "[0]", "needs at least 2 points"),
        ("values: [10, 20, 30]", "values: [10, abc, 30]",
         "values[1]: Input should be a valid number"),
        ("values: [10, 20, 30]", "values: [[10, 20, 30]]", "1-D map needs a flat list"),
        ("name: demo\n", "name: ''\n", "name: String should have at least 1"),
        ("values: [10, 20, 30]", "values: [10, '20', 30]", "values[1]: Input should be a valid"),
        ("values: [10, 20, 30]", "values: [10, true, 30]", "values[1]: Input should be a valid"),
        ("[0, 100, 200]", "[0, '100', 200]", "axes.speed_rad_s.1: Input should be a valid"),
    ],
)
def test_bad_1d(tmp_path: Path, old: str, new: str, fragment: str) -> None:
    assert old in GOOD_1D
    p = write(tmp_path, GOOD_1D.replace(old, new, 1))
    with pytest.raises(MapFileError) as ei:
        load_table(p)
    msg = str(ei.value)
    assert msg.startswith(f"map file {p}: "), msg
    assert fragment in msg, msg


@pytest.mark.parametrize(
    ("old", "new", "fragment"),
    [
        ("  - [10, 11, 12]\n", "", "values: 1 rows for 2 points of axis 'speed_rad_s'"),
        ("[10, 11, 12]", "[10, 11]", "row 1 has 2 values for 3 points of axis 'torque_nm'"),
        ("  torque_nm: [0, 10, 20]\n", "  torque_nm: [0, 10, 20]\n  soc: [0, 1]\n",
         "need 1 or 2 axes, got 3"),
        ("[0, 1, 2]", "[0, .nan, 2]", "values: NaN or infinite"),
    ],
)
def test_bad_2d(tmp_path: Path, old: str, new: str, fragment: str) -> None:
    assert old in GOOD_2D
    p = write(tmp_path, GOOD_2D.replace(old, new, 1))
    with pytest.raises(MapFileError, match="map file .*m.yaml: ") as ei:
        load_table(p)
    assert fragment in str(ei.value), str(ei.value)


def test_not_yaml_not_mapping_missing(tmp_path: Path) -> None:
    with pytest.raises(MapFileError, match="not valid YAML"):
        load_table(write(tmp_path, "name: [unclosed\n"))
    with pytest.raises(MapFileError, match="expected a mapping of keys, got list"):
        load_table(write(tmp_path, "- 1\n- 2\n"))
    with pytest.raises(MapFileError, match="cannot read"):
        load_table(tmp_path / "absent.yaml")
    with pytest.raises(MapFileError, match="not a directory"):
        load_map_set(tmp_path / "nowhere")
    empty = tmp_path / "empty"
    empty.mkdir()
    with pytest.raises(MapFileError, match="contains no"):
        load_map_set(empty)


def test_2d_bad_cell_named_by_row_and_column(tmp_path: Path) -> None:
    p = write(tmp_path, GOOD_2D.replace("[10, 11, 12]", "[10, x, 12]"))
    with pytest.raises(MapFileError) as ei:
        load_table(p)
    assert "values[1][1]: Input should be a valid number" in str(ei.value)
    assert "list[" not in str(ei.value)
