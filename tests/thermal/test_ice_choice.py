"""ICE model choice at the interfaces: vehicle config, start request, simulate CLI (FMU)."""

from __future__ import annotations

import hashlib
import json
from pathlib import Path

import pytest
import yaml

from realtime_worker import contract as c
from realtime_worker.__main__ import main
from realtime_worker.contract import IceModel
from realtime_worker.contract.runspec import RunSpec
from realtime_worker.io.vehicle_files import DEFAULT_VEHICLE, VehicleConfigError, parse_vehicle
from realtime_worker.setup.build import ice_choice

CYCLE_CSV = "time_s,speed_kmh\n0,0\n5,0\n15,40\n35,40\n45,0\n50,0\n"


def _cfg_dict() -> dict:
    return yaml.safe_load(DEFAULT_VEHICLE.read_text())


def test_vehicle_config_ice_model_keys() -> None:
    d = _cfg_dict()
    assert ice_choice(parse_vehicle(d)).model is IceModel.MAP  # default unchanged
    d["ice"]["model"] = "thermal"
    d["ice"]["start_temp_c"] = -7.0
    ch = ice_choice(parse_vehicle(d))
    assert ch.model is IceModel.THERMAL and ch.start_temp_k == pytest.approx(266.15)
    spec = RunSpec(cycle="nedc", hot_start=True)
    assert ice_choice(parse_vehicle(d), spec).hot_start  # an override wins
    d["ice"]["model"] = "fmu"
    with pytest.raises(VehicleConfigError, match="ice.fmu"):
        parse_vehicle(d)
    d["ice"]["model"] = "gt_power"
    with pytest.raises(VehicleConfigError, match="ice.model"):
        parse_vehicle(d)


def test_strategy_warm_up_key_converts_to_kelvin() -> None:
    from realtime_worker.io.vehicle_files import strategy_params

    d = _cfg_dict()
    assert strategy_params(parse_vehicle(d).strategy).e_drive_min_coolant_temp_k == -float("inf")
    d["strategy"]["e_drive_min_coolant_temp_c"] = 50.0
    s = strategy_params(parse_vehicle(d).strategy)
    assert s.e_drive_min_coolant_temp_k == pytest.approx(323.15)


def test_start_args_carry_the_run_spec_and_round_trip() -> None:
    full = c.RpcRequest(c.RpcMethod.START, c.StartArgs(c.RunSpec(
        cycle="nedc", vehicle="golf_gte_p2", ice_model=c.IceModel.THERMAL, start_temp_c=5.0,
        hot_start=False)), "alice")
    assert c.decode_request("start", c.encode_request(full)) == full
    data = b"PK\x05\x06" + bytes(18)  # the bytes travel as they are; the worker checks them
    fmu = c.RpcRequest(c.RpcMethod.START, c.StartArgs(c.RunSpec(
        cycle="nedc", vehicle="v", ice_model=c.IceModel.FMU, fmu=hashlib.sha256(data).hexdigest()),
        run_id="r1", cycle_csv="time_s,speed_kmh\n0,0\n9,0\n", fmu_bytes=data,
        fmu_mapping="inputs: {}\n"))
    assert c.decode_request("start", c.encode_request(fmu)) == fmu
    r = c.make_request("start", {"spec": {"cycle": "nedc", "ice_model": "thermal",
                                          "hot_start": True}})
    assert isinstance(r.args, c.StartArgs)
    assert r.args.spec.ice_model is c.IceModel.THERMAL and r.args.spec.hot_start is True
    with pytest.raises(c.ContractError, match=r"args\.spec\.ice_model: Input should be"):
        c.make_request("start", {"spec": {"cycle": "nedc", "ice_model": "steam"}})
    with pytest.raises(c.ContractError, match=r"args\.spec\.start_temp_c: .*less than or equal "
                       "to 120"):
        c.make_request("start", {"spec": {"cycle": "nedc", "ice_model": "thermal",
                                          "start_temp_c": 500.0}})


# ---- FMU through the simulate CLI (toy FMU built in the test, nothing binary committed) ----

@pytest.fixture(scope="module")
def toy_fmu(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Path]:
    pytest.importorskip("fmpy")
    builder = pytest.importorskip("pythonfmu.builder")
    from tests.thermal.test_fmu_ice import FMU_SOURCE, GOOD

    d = tmp_path_factory.mktemp("fmu_cli")
    src = d / "toy_engine.py"
    src.write_text(FMU_SOURCE)
    fmu = Path(builder.FmuBuilder.build_FMU(src, dest=d))
    mapping = d / "mapping.yaml"
    mapping.write_text(yaml.safe_dump(GOOD))
    return fmu, mapping


def test_simulate_cli_runs_a_cycle_with_the_fmu_ice(toy_fmu: tuple[Path, Path],
                                                    tmp_path: Path) -> None:
    fmu, mapping = toy_fmu
    cyc = tmp_path / "short.csv"
    cyc.write_text(CYCLE_CSV)
    out = tmp_path / "out"
    rc = main(["simulate", "--vehicle", str(DEFAULT_VEHICLE.parent / "golf_tsi_conventional.yaml"),
               "--cycle", str(cyc), "--dt", "0.01", "--out", str(out), "--no-plots",
               "--no-compare", "--quiet", "--ice", "fmu", "--fmu", str(fmu),
               "--fmu-mapping", str(mapping)])
    assert rc == 0
    s = json.loads((out / "summary.json").read_text())
    assert s["ice_model"] == "fmu"
    assert s["fuel_kg"] > 0.0
    assert s["speed_error_max_kmh"] < 3.0  # the FMU engine drives the trace
    assert abs(s["energy_balance_residual_share"]) < 1e-3
    assert s["coolant_temp_end_c"] is None  # no thermal network with the FMU ICE


def test_wrong_fmu_or_mapping_refused_before_the_run(toy_fmu: tuple[Path, Path],
                                                     tmp_path: Path,
                                                     capsys: pytest.CaptureFixture[str]) -> None:
    fmu, mapping = toy_fmu
    cyc = tmp_path / "short.csv"
    cyc.write_text(CYCLE_CSV)
    bad_map = tmp_path / "bad.yaml"
    bad = yaml.safe_load(mapping.read_text())
    bad["outputs"]["torque_nm"] = "no_such_variable"
    bad_map.write_text(yaml.safe_dump(bad))
    not_fmu = tmp_path / "engine.fmu"
    not_fmu.write_text("not a zip")
    cases = [(fmu, bad_map, "no_such_variable"), (not_fmu, mapping, "engine.fmu"),
             (tmp_path / "missing.fmu", mapping, "does not exist")]
    for f, m, needle in cases:
        out = tmp_path / f"out_{needle}"
        rc = main(["simulate", "--cycle", str(cyc), "--dt", "0.01", "--out", str(out),
                   "--no-plots", "--no-compare", "--quiet", "--ice", "fmu", "--fmu", str(f),
                   "--fmu-mapping", str(m)])
        err = capsys.readouterr().err
        assert rc == 2 and needle in err, err
        assert not out.exists()  # refused before the run: nothing written
    rc = main(["simulate", "--cycle", str(cyc), "--out", str(tmp_path / "o"), "--ice", "fmu"])
    assert rc == 2 and "needs an FMU and its mapping" in capsys.readouterr().err


def test_start_temperature_without_the_thermal_ice_is_refused(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """--start-temp-c / --hot-start only mean something for the thermal ICE: with the map ICE
    the run is refused (exit 2, naming the flag and what it needs) instead of silently
    ignoring them; so is a vehicle whose own model is not thermal."""
    cyc = tmp_path / "short.csv"
    cyc.write_text(CYCLE_CSV)
    for extra, flag in ((["--start-temp-c", "10"], "--start-temp-c"), (["--hot"], "--hot-start")):
        for model in (["--ice", "map"], []):  # given, or the default vehicle's own (map)
            out = tmp_path / f"out{len(extra)}{len(model)}"
            rc = main(["simulate", "--cycle", str(cyc), "--dt", "0.01", "--out", str(out),
                       "--no-plots", "--no-compare", "--quiet", *model, *extra])
            err = capsys.readouterr().err
            field = flag.removeprefix("--").replace("-", "_")  # the vehicle's model: the field
            assert rc == 2 and (f"{flag} applies only with" in err
                                or f"{field} applies only with" in err), err
            assert "ice_model=thermal" in err or "--ice-model=thermal" in err, err
            assert not out.exists()
