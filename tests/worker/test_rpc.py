"""Every rpc of the real worker with good and bad payloads, every forbidden transition refused
with a reason, and live parameter edits (strategy, driver, ICE-ECU over CAN)."""

from __future__ import annotations

import json
from collections.abc import Iterator
from pathlib import Path

import msgpack
import pytest
from asammdf import MDF

from realtime_worker import contract as c
from realtime_worker.runtime.bench_config import load_bench_config
from tests.helpers import start_args
from tests.worker.conftest import ROOT, Rig, wait_until, write_cycle

pytestmark = pytest.mark.timeout(300)
DONE = (c.RunState.FINISHED, c.RunState.ABORTED, c.RunState.FAULT)
METHODS = [m.value for m in c.RpcMethod]


@pytest.fixture(scope="module")
def r(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Rig]:
    rig = Rig(tmp_path_factory.mktemp("rpc"))
    try:
        rig.start_worker()
        yield rig
    finally:
        rig.close()


def refused(rep: c.RpcReply, *words: str,
            code: c.ErrorCode = c.ErrorCode.REFUSED) -> None:
    assert not rep.ok and rep.error is not None, rep
    assert rep.error.code is code, rep.error
    for w in words:
        assert w in rep.error.message, (w, rep.error.message)


@pytest.mark.parametrize("method", METHODS)
def test_malformed_payload_is_bad_request(r: Rig, method: str) -> None:
    for payload in (b"\xc1garbage", msgpack.packb({"v": 99, "args": {}}),
                    msgpack.packb({"v": 1, "args": {"nonsense": 1}})):
        rep = r.link.call_raw("virtual", method, payload, timeout_s=5.0)
        assert not rep.ok and rep.error is not None
        assert rep.error.code is c.ErrorCode.BAD_REQUEST, (method, rep.error)
    assert r.col.last_status() is not None and r.col.last_status().state is c.RunState.IDLE


def test_unknown_method_and_wrong_types(r: Rig) -> None:
    rep = r.link.call_raw("virtual", "frobnicate", b"", timeout_s=5.0)
    assert not rep.ok and rep.error is not None and rep.error.code is c.ErrorCode.UNKNOWN_METHOD
    for args, field in (({"spec": {"cycle": 5}}, "args.spec.cycle"),
                        ({"spec": {"cycle": "nedc", "vehicle": "../etc/passwd"}},
                         "args.spec.vehicle"),
                        ({"spec": {"cycle": "nedc", "ice_model": "map", "hot_start": True}},
                         "hot_start applies only with ice_model=thermal")):
        rep = r.link.call_raw("virtual", "start", msgpack.packb({"v": 1, "args": args}),
                              timeout_s=5.0)
        assert rep.error is not None and rep.error.code is c.ErrorCode.BAD_REQUEST, rep
        assert field in rep.error.message, rep.error.message
    rep = r.link.call_raw("virtual", c.FAULT_METHOD, b"\x01", timeout_s=5.0)
    assert rep.error is not None and rep.error.code is c.ErrorCode.BAD_REQUEST


def test_start_refusals_name_the_problem(r: Rig, tmp_path: Path) -> None:
    bad = c.ErrorCode.BAD_REQUEST  # the request's content is wrong, not the worker's state
    cases = [
        (start_args("nedc", vehicle="no_such_car"), "unknown vehicle", c.ErrorCode.REFUSED),
        (start_args("no_such_cycle"), "unknown cycle", bad),
        (start_args("nedc@100:5000"), "slice", bad),
        (start_args("nedc", "../escape"), "run id", c.ErrorCode.REFUSED),
        # the vehicle's own ICE model (map) takes no start temperature
        (start_args("nedc", start_temp_c=10.0), "start_temp_c applies only with ice_model",
         None),
        # a path is not a cycle: uploaded cycles travel as their content
        ({"spec": {"cycle": str(ROOT / "cycles" / "nedc.csv")}}, "cycle", bad),
    ]
    bad_csv = tmp_path / "bad.csv"
    bad_csv.write_text("time_s,speed_kmh\n0,0\n1,-5\n")
    cases.append((start_args(bad_csv), "uploaded cycle 'bad': cycle file CSV refused:\n  CSV "
                  "line 3: speed_kmh is negative", bad))
    for args, words, code in cases:
        rep = r.call("start", args)
        refused(rep, words, code=code if code is not None else rep.error.code)  # type: ignore[union-attr]
    assert r.col.last_status().state is c.RunState.IDLE  # type: ignore[union-attr]
    assert not list((r.data_dir / "runs").glob("*escape*"))


def test_idle_refusals(r: Rig) -> None:
    for m in ("pause", "resume", "stop", "abort", "reset"):
        refused(r.call(m), f"cannot {m}", "run is idle", "allowed:")


def test_get_params(r: Rig) -> None:
    rep = r.call("get_params")
    assert rep.ok
    vals = rep.result["values"]
    assert {"soc_edrive_min", "driver_kp_n_per_mps", "ice_ecu_lambda_target"} <= set(vals)
    rep = r.call("get_params", {"names": ["soc_edrive_min"]})
    assert rep.ok and list(rep.result["values"]) == ["soc_edrive_min"]
    refused(r.call("get_params", {"names": ["nope"]}), "unknown")
    schema = r.link.get_schema("virtual")
    assert {p.name for p in schema.parameters} == set(vals)
    assert "bench_ice_torque_nm" in schema.channel_names


def test_lifecycle_transitions_and_live_params(r: Rig) -> None:
    cyc = write_cycle(r.tmp / "life.csv", duration_s=40).resolve()
    run_id = r.start_run(str(cyc), pace="realtime")
    r.wait_state(run_id, c.RunState.RUNNING)
    refused(r.call("start", start_args("nedc")), "cannot start",
            "running")
    refused(r.call("reset"), "cannot reset", "running")
    refused(r.call("resume"), "cannot resume")
    # live edits: strategy and driver within bounds, ICE-ECU over CAN with its ack
    rep = r.call("set_params", {"values": {"soc_edrive_min": 0.31,
                                           "driver_kp_n_per_mps": 1.0 * r.call(
                                               "get_params").result["values"][
                                               "driver_kp_n_per_mps"]}})
    assert rep.ok and rep.result["accepted"]["soc_edrive_min"] == 0.31 and not rep.result["refused"]
    lam0 = r.call("get_params").result["values"]["ice_ecu_lambda_target"]
    rep = r.call("set_params", {"values": {"ice_ecu_lambda_target": 1.05}})
    assert rep.ok and rep.result["accepted"] == {"ice_ecu_lambda_target": pytest.approx(1.05)}
    # the reply's record of the edit, decided by the ICE-ECU's acknowledge over CAN
    ch = rep.result["changes"]["ice_ecu_lambda_target"]
    assert ch["old"] == lam0 and ch["new"] == pytest.approx(1.05) and ch["accepted"]
    rep = r.call("set_params", {"values": {"soc_edrive_min": 2.0}})
    assert rep.ok and not rep.result["accepted"]
    assert "above upper bound" in rep.result["refused"]["soc_edrive_min"]
    ch = rep.result["changes"]["soc_edrive_min"]
    assert (ch["old"], ch["new"], ch["accepted"]) == (0.31, 2.0, False)
    # the published param events carry the same structured record
    wait_until(lambda: any(e.kind is c.EventKind.PARAM and e.data.get("new") == 2.0
                           for e in r.col.events_of(run_id)), 5.0, "refused param event")
    evs = {(e.data.get("name"), e.data.get("new")): e for e in r.col.events_of(run_id)
           if e.kind is c.EventKind.PARAM}
    ok_ev = evs[("soc_edrive_min", 0.31)]
    assert ok_ev.data["accepted"] and ok_ev.data["reason"] == "" and "old" in ok_ev.data
    bad = evs[("soc_edrive_min", 2.0)]
    assert bad.data["old"] == 0.31 and not bad.data["accepted"]
    assert "above upper bound" in bad.data["reason"] and bad.severity is c.Severity.WARNING
    rep = r.call("set_params", {"values": {"ice_ecu_rev_limit_rpm": 6000.0}})
    assert "frozen during a run" in rep.result["refused"]["ice_ecu_rev_limit_rpm"]
    rep = r.call("set_params", {"values": {"no_such": 1.0}})
    assert rep.result["refused"]["no_such"] == "unknown parameter"
    assert r.call("get_params", {"names": ["soc_edrive_min"]}).result["values"] == {
        "soc_edrive_min": 0.31}
    # pause: model time stands still, the run state says so; resume; stop
    rep = r.call("pause")
    assert rep.ok and rep.result["state"] == "paused"
    st = r.wait_state(run_id, c.RunState.PAUSED)
    refused(r.call("pause"), "cannot pause", "paused")
    wait_until(lambda: (s := r.col.last_status()) is not None and s.seq > st.seq + 1, 5.0,
               "two more status messages")
    assert r.col.last_status().t_s == pytest.approx(st.t_s)  # type: ignore[union-attr]
    assert r.call("resume").ok
    r.wait_state(run_id, c.RunState.RUNNING)
    rep = r.call("stop", {"reason": "enough"})
    assert rep.ok
    st = r.wait_state(run_id, *DONE)
    assert st.state is c.RunState.FINISHED
    for m in ("pause", "resume", "stop", "abort"):
        refused(r.call(m), f"cannot {m}", "finished")
    data = json.loads((r.data_dir / "runs" / run_id / "run.json").read_text())
    assert "enough" in data["reason"] and data["parameters"]["soc_edrive_min"] == 0.31
    with MDF(r.data_dir / "runs" / run_id / "recording.mf4") as mdf:
        texts = [e.comment for e in mdf.events if e.name == "param"]
    assert any("soc_edrive_min" in x and "0.31" in x for x in texts), texts
    assert any("refused" in x and "soc_edrive_min" in x for x in texts), texts
    assert any("ice_ecu_lambda_target = 1.05 accepted over CAN" in x for x in texts), texts
    assert r.call("reset").ok
    r.wait_state(run_id, c.RunState.IDLE)


def test_abort_and_start_after_terminal(r: Rig) -> None:
    cyc = write_cycle(r.tmp / "ab.csv").resolve()
    run_id = r.start_run(str(cyc), pace="realtime")
    r.wait_state(run_id, c.RunState.RUNNING)
    assert r.call("abort", {"reason": "operator test"}).ok
    st = r.wait_state(run_id, *DONE)
    assert st.state is c.RunState.ABORTED and any("operator test" in a for a in st.alarms)
    # start straight from aborted (arm is allowed from finished/aborted)
    run2 = r.start_run(str(cyc), pace="offline")
    assert r.wait_state(run2, *DONE).state is c.RunState.FINISHED


def test_hardware_bench_is_realtime_only() -> None:
    cfg = load_bench_config(ROOT / "configs/benches/socketcan_example.yaml")
    assert not cfg.is_virtual and cfg.allowed_paces() == (c.Pace.REALTIME,)
    assert load_bench_config(ROOT / "configs/benches/virtual.yaml").allowed_paces() == tuple(
        c.Pace)
