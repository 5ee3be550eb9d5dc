"""The worker steps an FMU-backed ICE: a toy engine FMU built in the test (pythonfmu,
nothing binary committed) runs a cycle through a real worker process; a wrong mapping is
refused by the start rpc before anything is written."""

from __future__ import annotations

from pathlib import Path

import pytest
import yaml  # type: ignore[import-untyped]

pytest.importorskip("fmpy")
pythonfmu_builder = pytest.importorskip("pythonfmu.builder")

from realtime_worker import contract as c  # noqa: E402
from tests.helpers import start_args  # noqa: E402
from tests.thermal.test_fmu_ice import (  # noqa: E402
    ETA,
    GOOD,
    LHV_J_KG,
    build_toy_fmu,
)
from tests.worker.conftest import Rig  # noqa: E402
from tests.worker.test_run import DONE, check_recording, run_json  # noqa: E402

pytestmark = pytest.mark.timeout(240)
VEHICLE = "golf_gte_p2"  # the rig's bench limits include SOC: a hybrid (conventional: SOC 0)


@pytest.fixture(scope="module")
def toy_fmu(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return build_toy_fmu(tmp_path_factory.mktemp("fmu_worker"))


def _mapping(tmp: Path, doc: dict[str, object], name: str = "mapping.yaml") -> Path:
    p = tmp / name
    p.write_text(yaml.safe_dump(doc))
    return p.resolve()


def test_worker_runs_a_cycle_with_the_fmu_ice(rig: Rig, cycle_csv: Path, toy_fmu: Path,
                                               tmp_path: Path) -> None:
    m = _mapping(tmp_path, GOOD)
    run_id = rig.start_run(str(cycle_csv), vehicle=VEHICLE, ice_model="fmu",
                           fmu_file=toy_fmu, fmu_mapping_file=m)
    st = rig.wait_state(run_id, *DONE, timeout_s=120)
    assert st.state is c.RunState.FINISHED, st
    data = run_json(rig, run_id)
    assert data["ice_model"] == "fmu"
    res = data["results"]
    rows = res["recording"]["rows"]
    check_recording(rig.data_dir / "runs" / run_id / res["recording"]["mdf"], 24.0)
    # the FMU was stepped once per model step
    cost = res["fmu_step"]
    assert cost["steps"] == pytest.approx(rows, abs=2)
    assert cost["mean_us"] > 0.0
    # the toy's fuel law (P / (eta LHV)) bounds the run's fuel: no more than the toy at its
    # full load of 250 N m at the highest crank speed for the whole 24 s (the hybrid may
    # drive this short urban trace electrically: fuel 0 is allowed)
    assert 0.0 <= res["fuel_kg"] < 250.0 * 650.0 / (ETA * LHV_J_KG) * 24.0


def test_wrong_fmu_mapping_refused_by_the_start_rpc(rig: Rig, cycle_csv: Path, toy_fmu: Path,
                                                    tmp_path: Path) -> None:
    bad = _mapping(tmp_path, {**GOOD, "inputs": {**GOOD["inputs"], "speed_rad_s": "n_eng"}},
                   "bad.yaml")
    rep = rig.call("start", start_args(cycle_csv, vehicle=VEHICLE, ice_model="fmu",
                                       fmu_file=toy_fmu, fmu_mapping_file=bad),
                   timeout_s=20.0)
    assert not rep.ok and rep.error is not None
    assert "'n_eng' not in the FMU" in rep.error.message, rep.error.message
    assert not any((rig.data_dir / "runs").glob("*"))  # refused before anything is written


def test_realtime_pace_probes_the_fmu_and_runs(rig: Rig, cycle_csv: Path, toy_fmu: Path,
                                               tmp_path: Path) -> None:
    """pace realtime: the start rpc probes the FMU's step cost on a throw-away instance (the
    toy's ~0.1 ms is inside the 400 us budget; the refusal itself is tested in
    tests/thermal/test_fmu_ice.py with a zero budget) and the run goes through."""
    m = _mapping(tmp_path, GOOD)
    rep = rig.call("start", start_args(cycle_csv, vehicle=VEHICLE, pace="realtime",
                                       ice_model="fmu", fmu_file=toy_fmu,
                                       fmu_mapping_file=m), timeout_s=20.0)
    assert rep.ok, rep.error
    run_id = str(rep.result["run_id"])
    st = rig.wait_state(run_id, *DONE, timeout_s=120)
    assert st.state is c.RunState.FINISHED, st
    assert run_json(rig, run_id)["results"]["fmu_step"]["steps"] >= 24_000
