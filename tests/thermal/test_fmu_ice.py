"""FMU slot: a toy engine FMU is built in the test (pythonfmu) and run through fmpy."""

from __future__ import annotations

import csv
import textwrap
import zipfile
from pathlib import Path

import pytest

pytest.importorskip("fmpy")
pythonfmu_builder = pytest.importorskip("pythonfmu.builder")

from realtime_worker.io.fmu_ice import (  # noqa: E402
    FmuIce,
    FmuIceInputs,
    FmuMapping,
    FmuMappingError,
    check_model_description,
    load_mapping,
)

LHV_J_KG = 43.0e6
ETA = 0.30
FULL_LOAD_NM = 250.0

FMU_SOURCE = textwrap.dedent(
    f"""
    from pythonfmu import Fmi2Causality, Fmi2Slave, Fmi2Variability, Integer, Real


    class ToyEngine(Fmi2Slave):
        author = "hevbench tests"
        description = "torque = min(demand, full load); fuel = P / (eta LHV)"

        def __init__(self, **kwargs):
            super().__init__(**kwargs)
            self.speed = 0.0
            self.trq_req = 0.0
            self.t_cool = 300.0
            self.trq = 0.0
            self.mf_fuel = 0.0
            self.t_exh = 300.0
            self.gear = 0
            self.full_load = {FULL_LOAD_NM}
            self.register_variable(Real("speed", causality=Fmi2Causality.input))
            self.register_variable(Real("trq_req", causality=Fmi2Causality.input))
            self.register_variable(Real("t_cool", causality=Fmi2Causality.input))
            self.register_variable(Real("trq", causality=Fmi2Causality.output))
            self.register_variable(Real("mf_fuel", causality=Fmi2Causality.output))
            self.register_variable(Real("t_exh", causality=Fmi2Causality.output))
            self.register_variable(
                Integer("gear", causality=Fmi2Causality.output,
                        variability=Fmi2Variability.discrete)
            )
            self.register_variable(
                Real("full_load", causality=Fmi2Causality.parameter,
                     variability=Fmi2Variability.tunable)
            )

        def do_step(self, current_time, step_size):
            self.trq = min(self.trq_req, self.full_load)
            self.mf_fuel = max(self.trq * self.speed, 0.0) / ({ETA} * {LHV_J_KG})
            self.t_exh = 600.0 + 2.0 * max(self.trq, 0.0)
            return True
    """
)

GOOD = {
    "inputs": {"speed_rad_s": "speed", "torque_demand_nm": "trq_req", "coolant_temp_k": "t_cool"},
    "outputs": {"torque_nm": "trq", "fuel_rate_kg_s": "mf_fuel", "exhaust_temp_k": "t_exh"},
    "parameters": {"full_load": FULL_LOAD_NM},
}


def build_toy_fmu(d: Path) -> Path:
    """The toy FMU (FMU_SOURCE) built with pythonfmu in the folder ``d``: its .fmu file."""
    src = d / "toy_engine.py"
    src.write_text(FMU_SOURCE)
    return Path(pythonfmu_builder.FmuBuilder.build_FMU(src, dest=d)).resolve()


@pytest.fixture(scope="module")
def toy_fmu(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return build_toy_fmu(tmp_path_factory.mktemp("fmu"))


def test_fmu_runs_nedc_and_fuel_matches_its_formula(toy_fmu: Path) -> None:
    nedc = Path(__file__).resolve().parents[2] / "cycles" / "nedc.csv"
    with nedc.open() as f:
        v = [float(r["speed_kmh"]) / 3.6 for r in csv.DictReader(f)]
    expected_fuel = 0.0
    fuel = 0.0
    dt = 0.1
    with FmuIce(toy_fmu, FmuMapping.model_validate(GOOD)) as ice:
        t = 0.0
        for vi in v:
            speed = max(84.0, 28.0 * vi)
            demand = 20.0 + 3.0 * vi  # crude road load, N m at the crank
            for _ in range(10):
                out = ice.step(t, dt, FmuIceInputs(speed_rad_s=speed, torque_demand_nm=demand))
                fuel += out.fuel_rate_kg_s * dt
                expected_fuel += min(demand, FULL_LOAD_NM) * speed / (ETA * LHV_J_KG) * dt
                t += dt
        assert out.exhaust_temp_k == pytest.approx(600.0 + 2.0 * demand)
        assert out.exhaust_mass_flow_kg_s is None
    assert fuel == pytest.approx(expected_fuel, rel=1e-9)
    assert 0.1 < fuel < 2.0  # kg over an NEDC: the toy's crude loads stay in a sane range


def test_parameter_start_value_is_applied(toy_fmu: Path) -> None:
    m = dict(GOOD, parameters={"full_load": 100.0})
    with FmuIce(toy_fmu, FmuMapping.model_validate(m)) as ice:
        out = ice.step(0.0, 0.01, FmuIceInputs(speed_rad_s=200.0, torque_demand_nm=180.0))
    assert out.torque_nm == pytest.approx(100.0)


@pytest.mark.parametrize(
    ("change", "message"),
    [
        ({"inputs": {**GOOD["inputs"], "speed_rad_s": "n_eng"}}, "'n_eng' not in the FMU"),
        (
            {
                "inputs": {**GOOD["inputs"], "oil_temp_k": "t_exh"},
                "outputs": {"torque_nm": "trq", "fuel_rate_kg_s": "mf_fuel"},
            },
            "causality 'output', needs 'input'",
        ),
        ({"outputs": {**GOOD["outputs"], "exhaust_mass_flow_kg_s": "gear"}}, "type Integer"),
        ({"parameters": {"speed": 1.0}}, "causality 'input', needs 'parameter'"),
    ],
)
def test_mismatched_mapping_is_refused_before_the_run(
    toy_fmu: Path, change: dict[str, object], message: str
) -> None:
    with pytest.raises(FmuMappingError, match=message):
        FmuIce(toy_fmu, FmuMapping.model_validate({**GOOD, **change}))


def test_all_problems_reported_together(toy_fmu: Path) -> None:
    m = {**GOOD, "outputs": {"torque_nm": "nope", "fuel_rate_kg_s": "gear"}}
    with pytest.raises(FmuMappingError) as err:
        FmuIce(toy_fmu, FmuMapping.model_validate(m))
    assert len(err.value.problems) == 2


def test_not_an_fmu_is_refused(tmp_path: Path) -> None:
    bad = tmp_path / "engine.fmu"
    with zipfile.ZipFile(bad, "w") as z:
        z.writestr("hello.txt", "not an FMU")
    with pytest.raises(FmuMappingError, match="not a readable FMU"):
        FmuIce(bad, FmuMapping.model_validate(GOOD))
    with pytest.raises(FmuMappingError, match="does not exist"):
        FmuIce(tmp_path / "missing.fmu", FmuMapping.model_validate(GOOD))


FMI3_XML = """<?xml version="1.0" encoding="UTF-8"?>
<fmiModelDescription fmiVersion="3.0" modelName="toy3"
    instantiationToken="{11111111-2222-3333-4444-555555555555}">
  <CoSimulation modelIdentifier="toy3"/>
  <ModelVariables>
    <Float64 name="time" valueReference="0" causality="independent" variability="continuous"/>
    <Float64 name="speed" valueReference="1" causality="input" start="0"/>
    <Float64 name="trq_req" valueReference="2" causality="input" start="0"/>
    <Float64 name="trq" valueReference="3" causality="output"/>
    <Float64 name="mf_fuel" valueReference="4" causality="output"/>
  </ModelVariables>
  <ModelStructure>
    <Output valueReference="3"/>
    <Output valueReference="4"/>
  </ModelStructure>
</fmiModelDescription>
"""


def test_fmi3_variables_are_checked_as_float64(tmp_path: Path) -> None:
    """FMI 3.0 co-simulation passes the check with Float64 variables; a mapped variable of
    another type or causality is refused (a real FMI 3 FMU runs in
    tests/security/test_fmu_store.py)."""
    fmu = tmp_path / "toy3.fmu"
    with zipfile.ZipFile(fmu, "w") as z:
        z.writestr("modelDescription.xml", FMI3_XML)
    m = {
        "inputs": {"speed_rad_s": "speed", "torque_demand_nm": "trq_req"},
        "outputs": {"torque_nm": "trq", "fuel_rate_kg_s": "mf_fuel"},
    }
    assert check_model_description(fmu, FmuMapping.model_validate(m)).fmiVersion == "3.0"
    m["outputs"]["torque_nm"] = "time"
    with pytest.raises(FmuMappingError, match="'time' has causality 'independent'"):
        check_model_description(fmu, FmuMapping.model_validate(m))


def test_mapping_yaml_validation(tmp_path: Path) -> None:
    p = tmp_path / "map.yaml"
    p.write_text("inputs: {speed_rad_s: speed}\noutputs: {torque_nm: trq, fuel_rate_kg_s: f}\n")
    with pytest.raises(ValueError, match="torque_demand_nm or pedal_share"):
        load_mapping(p)
    p.write_text(
        "inputs: {speed_rad_s: s, pedal_share: p}\n"
        "outputs: {torque_nm: t, fuel_rate_kg_s: f}\nwheels: 4\n"
    )
    with pytest.raises(ValueError, match="wheels"):
        load_mapping(p)
    p.write_text(
        "inputs: {speed_rad_s: s, pedal_share: p}\noutputs: {torque_nm: t, fuel_rate_kg_s: f}\n"
    )
    assert load_mapping(p).inputs


def test_fmu_too_slow_for_real_time_is_refused(toy_fmu: Path, tmp_path: Path) -> None:
    """The worker refuses realtime pace for an FMU whose probed step cost exceeds the budget
    (budget 0 here: always exceeded, no timing is asserted); the cost itself is reported."""
    import yaml  # type: ignore[import-untyped]

    from realtime_worker.contract import IceModel
    from realtime_worker.setup.build import IceChoice, check_fmu_realtime

    m = tmp_path / "mapping.yaml"
    m.write_text(yaml.safe_dump(GOOD))
    choice = IceChoice(model=IceModel.FMU, fmu_path=toy_fmu, fmu_mapping_path=m)
    with pytest.raises(ValueError, match="above the real-time budget of 0 us"):
        check_fmu_realtime(choice, 0.001, budget_us=0.0)
    assert check_fmu_realtime(choice, 0.001, budget_us=1e9) > 0.0
