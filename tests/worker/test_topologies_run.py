"""Every topology in the real worker on the virtual bench: a whole NEDC each with the engine
on the bench (the dyno follows the model's crank speed, decoupled from the wheels in the
power split and the series; the model reads the measured torque over CAN), recorded at 1 kHz
(with the MG1 channels where there is an MG1). The conventional twin starts its bench engine
from rest with its starter, as a car does."""

from __future__ import annotations

import json
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest
from asammdf import MDF

from realtime_worker import contract as c
from tests.worker.conftest import Rig


@pytest.fixture
def long_rig(tmp_path: Path) -> Iterator[Rig]:
    """A worker that may live 560 s: a whole NEDC as fast as a loaded 2-core machine runs it
    (the default rig stops after 150 s)."""
    r = Rig(tmp_path, max_s=560.0)
    try:
        r.start_worker()
        yield r
    finally:
        r.close()


pytestmark = pytest.mark.timeout(600)
DONE = (c.RunState.FINISHED, c.RunState.ABORTED, c.RunState.FAULT)


@pytest.mark.parametrize(("vehicle", "topology", "fuel_lo", "fuel_hi"), [
    ("golf_gte_p2", "parallel_p2", 3.8, 5.2),
    ("prius3_power_split", "power_split", 3.0, 4.5),
    ("qashqai_epower_series", "series", 4.5, 7.0),
    ("golf_tsi_conventional", "conventional", 5.0, 7.5),
])
def test_every_topology_runs_a_whole_nedc_with_the_engine_on_the_bench(
        long_rig: Rig, vehicle: str, topology: str, fuel_lo: float, fuel_hi: float) -> None:
    """(The simulated ICE takes the same model path as the offline runs of tests/model.)"""
    rig = long_rig
    run_id = rig.start_run("nedc", vehicle=vehicle, ice_source="bench", pace="offline")
    st = rig.wait_state(run_id, *DONE, timeout_s=540)
    assert st.state is c.RunState.FINISHED, st
    run_dir = rig.data_dir / "runs" / run_id
    res = json.loads((run_dir / "run.json").read_text())["results"]
    assert res["topology"] == topology and res["completion_pct"] == 100.0
    assert res["trace_violation_share"] == 0.0
    assert fuel_lo < res["fuel_l_per_100km"] < fuel_hi, res["fuel_l_per_100km"]
    with MDF(run_dir / "recording.mf4") as mdf:
        w_ice = mdf.get("ice_speed_rad_s").samples
        v = mdf.get("speed_mps").samples
        mg1 = mdf.get("mg1_speed_rad_s").samples
        fuel = mdf.get("fuel_rate_kg_s").samples
    assert len(w_ice) == 1_180_000
    assert w_ice.min() >= 0.0  # a crank is never turned backwards
    if topology == "conventional":
        # started from rest by the starter: the bench engine fires within 2 s and idles at
        # its ECU's 750 rpm before the first acceleration at 11 s
        assert w_ice[0] < 5.0 and (fuel[:2000] > 0.0).any()
        assert abs(np.median(w_ice[5000:10_000]) * 30.0 / np.pi - 750.0) < 10.0
    if topology in ("power_split", "series"):
        assert np.isfinite(mg1).all()
        # the crank speed the dyno follows is the model's own, not tied to the wheels
        on = w_ice > 50.0
        assert on.any() and np.ptp(w_ice[on & (np.abs(v * 3.6 - 50.0) < 2.0)]) > 50.0
    else:
        assert np.isnan(mg1).all()
