"""Start request with the thermal ICE: the worker runs it; an FMU run without an FMU is
refused."""

from __future__ import annotations

from pathlib import Path

import pytest
from asammdf import MDF

from realtime_worker import contract as c
from tests.helpers import start_args
from tests.worker.conftest import Rig
from tests.worker.test_run import DONE, run_json


def test_thermal_ice_run_through_the_worker(rig: Rig, cycle_csv: Path) -> None:
    run_id = rig.start_run(str(cycle_csv), ice_model="thermal", start_temp_c=10.0)
    st = rig.wait_state(run_id, *DONE, timeout_s=120)
    assert st.state is c.RunState.FINISHED, st
    data = run_json(rig, run_id)
    assert data["ice_model"] == "thermal"
    res = data["results"]
    assert res["ice_model"] == "thermal"
    # 24 s from a 10 degC soak: the coolant has barely moved
    assert res["coolant_temp_end_c"] == pytest.approx(10.0, abs=5.0)
    assert res["thermal_balance_residual_share"] <= 1e-3
    # the catalyst of the cold start: heated (one phase), recorded with its unit
    assert res["catalyst_heating_phases"] >= 1
    assert res["catalyst_temp_end_c"] > 10.0
    with MDF(rig.data_dir / "runs" / run_id / "recording.mf4") as mdf:
        cat = mdf.get("catalyst_temp_k")
        heating = mdf.get("catalyst_heating")
    assert cat.unit == "K" and len(cat.samples) > 1000
    assert "catalyst" in cat.comment  # the channel's description travels as its comment
    assert float(cat.samples[-1]) > float(cat.samples[0])  # it warmed up
    assert float(heating.samples.max()) == 1.0  # the heating phase is in the record


def test_missing_fmu_refused_by_the_start_rpc(rig: Rig, cycle_csv: Path) -> None:
    """ice_model fmu without a stored FMU, on a vehicle that names none of its own."""
    rep = rig.call("start", start_args(cycle_csv, vehicle="golf_gte_p2", ice_model="fmu"))
    assert not rep.ok and rep.error is not None
    assert "ICE model fmu needs an FMU and its mapping" in rep.error.message, rep.error.message
