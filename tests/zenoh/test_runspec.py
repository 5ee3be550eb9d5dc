"""The RunSpec's rules, each with the error text it gives (realtime_worker/contract/runspec.py).

Each rule lives once, in the contract: the backend's 422, the worker's bad_request, the
offline CLI's error and the vehicle file's own start condition all come from these."""

from __future__ import annotations

import math
from typing import Any

import pytest
import yaml

from realtime_worker.contract import (
    APPLIES_WHEN,
    IceModel,
    IceSource,
    Pace,
    RunSpec,
    parse_spec,
)
from realtime_worker.io.vehicle_files import DEFAULT_VEHICLE, VehicleConfigError, parse_vehicle

SHA = "a" * 64  # a stored FMU's id (RunSpec.fmu)


def problem(**values: Any) -> str:
    with pytest.raises(ValueError) as exc:
        parse_spec({"cycle": "nedc", **values}, "spec")
    return str(exc.value)


def test_defaults_and_the_stored_form() -> None:
    s = RunSpec(cycle="nedc")
    assert (s.vehicle, s.ice_source, s.ice_model, s.pace, s.speed_factor, s.params) == (
        "golf_gte_p2", IceSource.SIMULATED, None, Pace.REALTIME, 1.0, {})
    assert s.stored() == {"cycle": "nedc"}  # null and default values left out
    full = parse_spec({"cycle": "wltc_class3b@0:120", "ice_model": "thermal", "hot_start": False,
                       "start_temp_c": -7, "pace": "accelerated", "speed_factor": 4,
                       "params": {"soc_edrive_min": 0.3, "ice_min_on_s": 2}})
    assert parse_spec(full.stored()) == full
    assert full.start_temp_c == -7.0 and isinstance(full.start_temp_c, float)
    assert (full.cycle_name, full.cycle_slice) == ("wltc_class3b", (0.0, 120.0))
    assert (s.cycle_name, s.cycle_slice) == ("nedc", None)


@pytest.mark.parametrize(("values", "text"), [
    # the start condition: the thermal ICE's, of the simulated engine, hot excludes a soak
    ({"ice_model": "thermal", "hot_start": True, "start_temp_c": 10.0},
     "start_temp_c applies only with hot_start=false (got hot_start=true)"),
    ({"ice_model": "map", "start_temp_c": 10.0},
     "start_temp_c applies only with ice_model=thermal (got ice_model=map)"),
    ({"ice_model": "fmu", "hot_start": True},
     "hot_start applies only with ice_model=thermal (got ice_model=fmu)"),
    ({"ice_source": "bench", "start_temp_c": 5.0},
     "start_temp_c applies only with ice_source=simulated (got ice_source=bench)"),
    ({"ice_source": "bench", "ice_model": "thermal"},
     "ice_model applies only with ice_source=simulated (got ice_source=bench)"),
    # a stored FMU with the FMU ICE only
    ({"ice_model": "thermal", "fmu": SHA},
     "fmu applies only with ice_model=fmu (got ice_model=thermal)"),
    # a speed factor with the accelerated pace only
    ({"speed_factor": 2.0}, "speed_factor applies only with pace=accelerated (got pace=realtime)"),
    ({"pace": "offline", "speed_factor": 2.0},
     "speed_factor applies only with pace=accelerated (got pace=offline)"),
])
def test_each_applies_when_rule_names_both_fields(values: dict[str, Any], text: str) -> None:
    assert problem(**values) == f"spec: {text}"


def test_every_rule_of_the_table_is_tested() -> None:
    tested = {"ice_model", "hot_start", "start_temp_c", "fmu", "speed_factor"}
    assert set(APPLIES_WHEN) == tested


def test_several_problems_are_named_together() -> None:
    text = problem(ice_source="bench", ice_model="thermal", start_temp_c=5.0)
    assert "ice_model applies only" in text and "start_temp_c applies only" in text


def test_what_asks_for_nothing_is_fine_anywhere() -> None:
    # false, null and the default ask for nothing: no rule applies to them
    assert RunSpec(cycle="nedc", ice_source="bench", hot_start=False, speed_factor=1.0)
    # a null ice_model is the vehicle's own: decided once the vehicle is known
    s = RunSpec(cycle="nedc", start_temp_c=10.0)
    assert s.for_vehicle("thermal").start_temp_c == 10.0
    with pytest.raises(ValueError, match=r"with the vehicle's own ICE model \(map\): "
                       r"start_temp_c applies only with ice_model=thermal"):
        s.for_vehicle("map")
    fmu = RunSpec(cycle="nedc", fmu=SHA)
    assert fmu.for_vehicle("fmu").fmu == SHA
    with pytest.raises(ValueError, match="fmu applies only with ice_model=fmu"):
        fmu.for_vehicle("thermal")
    assert RunSpec(cycle="nedc", ice_model="map").for_vehicle("thermal").ice_model is IceModel.MAP


@pytest.mark.parametrize(("temp", "ok"), [(-40.0, True), (120.0, True), (-40.01, False),
                                          (120.5, False), (math.nan, False), (math.inf, False)])
def test_start_temperature_bound(temp: float, ok: bool) -> None:
    if ok:
        assert RunSpec(cycle="nedc", ice_model="thermal", start_temp_c=temp).start_temp_c == temp
    else:
        assert problem(ice_model="thermal", start_temp_c=temp).startswith("spec.start_temp_c: ")


@pytest.mark.parametrize(("values", "text"), [
    ({"start_temp_c": "10"}, "spec.start_temp_c: Input should be a valid number"),
    ({"hot_start": 1}, "spec.hot_start: Input should be a valid boolean"),
    ({"ice_model": "steam"}, "spec.ice_model: Input should be 'map', 'thermal' or 'fmu'"),
    ({"pace": "warp"}, "spec.pace: Input should be 'realtime', 'accelerated' or 'offline'"),
    ({"turbo": True}, "spec.turbo: unknown field"),
    ({"speed_factor": 0.0, "pace": "accelerated"},
     "spec.speed_factor: Input should be greater than or equal to 0.001"),
    ({"vehicle": "../etc/passwd"}, "spec.vehicle: String should match pattern"),
    ({"params": {"Bad Name": 1}}, "spec.params.Bad Name.[key]: String should match pattern"),
    ({"params": {"x": [1]}}, "spec.params.x."),
    ({"fmu": "/x.fmu"}, "spec.fmu: String should match pattern"),
    ({"fmu_path": "/x.fmu"}, "spec.fmu_path: unknown field"),
])
def test_strict_types_and_fields(values: dict[str, Any], text: str) -> None:
    assert problem(**values).startswith(text), problem(**values)


@pytest.mark.parametrize(("cycle", "text"), [
    ("/data/uploads/x.csv", "String should match pattern"),
    ("a..b", "a cycle name has no '..'"),
    ("nedc@20:10", "slice 20:10: the start must be before the end"),
    ("nedc@10", "String should match pattern"),
    ("", "String should match pattern"),
])
def test_cycle_is_a_name_with_an_optional_slice(cycle: str, text: str) -> None:
    with pytest.raises(ValueError, match="spec.cycle: ") as exc:
        parse_spec({"cycle": cycle}, "spec")
    assert text in str(exc.value)


def test_json_schema_carries_the_rules() -> None:
    schema = RunSpec.model_json_schema()
    props = schema["properties"]
    assert schema["required"] == ["cycle"] and schema["additionalProperties"] is False
    assert schema["$defs"]["Pace"]["enum"] == [p.value for p in Pace]
    temp = next(t for t in props["start_temp_c"]["anyOf"] if t["type"] == "number")
    assert (temp["minimum"], temp["maximum"]) == (-40.0, 120.0)
    for name, cond in APPLIES_WHEN.items():
        assert props[name]["x-applies-when"] == {
            k: [str(v) if not isinstance(v, bool) else v for v in vs] for k, vs in cond.items()}
    assert props["cycle"]["x-options"] == "cycles"


def test_the_vehicle_file_start_condition_follows_the_same_rules() -> None:
    d = yaml.safe_load(DEFAULT_VEHICLE.read_text())
    d["ice"].update(model="thermal", hot_start=True, start_temp_c=5.0)
    with pytest.raises(VehicleConfigError, match="start_temp_c applies only with "
                       "hot_start=false"):
        parse_vehicle(d)
    d["ice"].update(hot_start=False, start_temp_c=130.0)
    with pytest.raises(VehicleConfigError, match="ice.start_temp_c: Input should be less than "
                       "or equal to 120"):
        parse_vehicle(d)
    d["ice"]["model"] = "steam"
    with pytest.raises(VehicleConfigError, match="ice.model"):
        parse_vehicle(d)


def test_the_bench_engine_takes_no_vehicle_model() -> None:
    s = RunSpec(cycle="nedc", ice_source="bench")
    assert s.for_vehicle("thermal") is s and s.ice_model is None
