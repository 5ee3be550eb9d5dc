"""Every YAML file hevbench reads refuses a key given twice (PyYAML alone keeps the last one
silently): vehicle, bench and map files, with the key and both lines in the message."""

from __future__ import annotations

from pathlib import Path

import pytest

from realtime_worker.io.map_files import MapFileError, read_map_file
from realtime_worker.io.vehicle_files import VEHICLES_DIR, VehicleConfigError, read_vehicle
from realtime_worker.io.yaml_unique import safe_load
from realtime_worker.runtime.bench_config import BenchConfigError, load_bench_config

ROOT = Path(__file__).resolve().parents[2]


def test_duplicate_key_names_key_and_lines() -> None:
    with pytest.raises(Exception, match=r"duplicate key 'a' \(line 3; first at line 1\)"):
        safe_load("a: 1\nb: 2\na: 3\n")
    # nested mappings and equal keys in different mappings are fine
    assert safe_load("x: {a: 1}\ny: {a: 2}\n") == {"x": {"a": 1}, "y": {"a": 2}}


def test_vehicle_file_with_a_setting_written_twice_is_refused(tmp_path: Path) -> None:
    src = (VEHICLES_DIR / "golf_tsi_conventional.yaml").read_text()
    p = tmp_path / "twice.yaml"
    p.write_text(src.replace("gearbox:\n", "gearbox:\n  cold_loss: foo\n", 1))
    with pytest.raises(VehicleConfigError, match="duplicate key 'cold_loss'"):
        read_vehicle(p)


def test_bench_and_map_files_refuse_duplicates(tmp_path: Path) -> None:
    bench = (ROOT / "configs" / "benches" / "virtual.yaml").read_text()
    assert "\nbench: virtual\n" in bench
    p = tmp_path / "bench.yaml"
    p.write_text(bench + "\nbench: again\n")
    with pytest.raises(BenchConfigError, match="duplicate key 'bench'"):
        load_bench_config(p)
    m = next((ROOT / "maps" / "dct6").glob("*.yaml")).read_text()
    q = tmp_path / "map.yaml"
    q.write_text(m + "\nname: again\n")
    with pytest.raises(MapFileError, match="duplicate key 'name'"):
        read_map_file(q)
