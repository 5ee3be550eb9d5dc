"""Vehicle files: both defaults load; bad files are refused with messages naming the problem."""

from __future__ import annotations

from pathlib import Path

import pytest
import yaml

from realtime_worker.io.vehicle_files import (
    DEFAULT_VEHICLE,
    VehicleConfigError,
    load_vehicle,
    read_vehicle,
)
from realtime_worker.model.params import Topology

BASE = yaml.safe_load(DEFAULT_VEHICLE.read_text())


def _write(tmp_path: Path, data: object) -> Path:
    p = tmp_path / "v.yaml"
    p.write_text(yaml.safe_dump(data))
    return p


def _variant(**changes: object) -> dict:
    d = yaml.safe_load(DEFAULT_VEHICLE.read_text())
    for path, value in changes.items():
        node = d
        keys = path.split("__")
        for k in keys[:-1]:
            node = node[k]
        if value is ...:
            del node[keys[-1]]
        else:
            node[keys[-1]] = value
    return d


def test_default_vehicles_load() -> None:
    vp = load_vehicle(None)
    assert vp.topology is Topology.PARALLEL_P2 and vp.em is not None
    assert vp.gearbox.ratios[0] > vp.gearbox.ratios[-1]
    conv = load_vehicle(DEFAULT_VEHICLE.parent / "golf_tsi_conventional.yaml")
    assert conv.topology is Topology.CONVENTIONAL and conv.em is None and conv.battery is None


@pytest.mark.parametrize(
    ("changes", "message"),
    [
        ({"body__mass_kgg": 1500}, "body.mass_kgg: unknown key"),
        ({"body__mass_kg": -5}, "body.mass_kg"),
        ({"body__drag_coeff": "fast"}, "body.drag_coeff"),
        ({"battery": ...}, "topology parallel_p2 needs sections: battery"),
        ({"gearbox__ratios": [3.5, 3.6, 1.0]}, "ratios must decrease"),
        ({"strategy__soc_load_increase_off": 0.40}, "hysteresis"),
        ({"strategy__soc_load_increase_off": 0.509}, "must be below soc_target"),
        ({"battery__soc_min": 0.9, "battery__soc_max": 0.5}, "soc_min"),
        ({"ice__maps": "maps/does_not_exist"}, "not a directory"),
        ({"topology": "series"}, "topology series needs sections: mg1, series"),
        ({"topology": "hydrogen"}, "topology"),
    ],
)
def test_bad_vehicle_files_are_refused_clearly(tmp_path: Path, changes: dict, message: str) -> None:
    p = _write(tmp_path, _variant(**changes))
    with pytest.raises(VehicleConfigError) as err:
        load_vehicle(p)
    assert message in str(err.value)
    assert str(p) in str(err.value)


def test_not_yaml_and_not_a_mapping(tmp_path: Path) -> None:
    p = tmp_path / "bad.yaml"
    p.write_text("body: [1, 2\n")
    with pytest.raises(VehicleConfigError, match="not valid YAML"):
        read_vehicle(p)
    p.write_text("- 1\n- 2\n")
    with pytest.raises(VehicleConfigError, match="mapping at the top level"):
        read_vehicle(p)
    with pytest.raises(VehicleConfigError, match="cannot read"):
        read_vehicle(tmp_path / "missing.yaml")
