"""The ECMS in the real worker on the virtual bench: chosen per run by the RunSpec's params,
the model reads the bench engine's torque and its decisions are recorded."""

from __future__ import annotations

import json

import numpy as np
from asammdf import MDF

from realtime_worker import contract as c
from realtime_worker.model.hev_ecu import IceOnReason
from tests.worker.conftest import Rig


def test_a_run_with_the_ecms_on_the_bench_engine(rig: Rig) -> None:
    run_id = rig.start_run("nedc@0:200", ice_source="bench", pace="offline",
                           params={"energy_management": "ecms"})
    st = rig.wait_state(run_id, c.RunState.FINISHED, c.RunState.ABORTED, c.RunState.FAULT,
                        timeout_s=120)
    assert st.state is c.RunState.FINISHED, st
    run_dir = rig.data_dir / "runs" / run_id
    run = json.loads((run_dir / "run.json").read_text())
    assert run["results"]["trace_violation_share"] == 0.0
    assert run["spec"]["params"] == {"energy_management": "ecms"}
    with MDF(run_dir / "recording.mf4") as mdf:
        reasons = mdf.get("ice_on_reasons").samples.astype(int)
        fuel = mdf.get("fuel_rate_kg_s").samples
    assert (reasons & int(IceOnReason.ECMS)).any()  # the ECMS started the bench engine
    assert (fuel > 0.0).any() and np.isfinite(fuel).all()
