"""No request kills the worker: a binary file sent as a cycle, a garbage or non-conforming FMU,
and (test_worker_fuzz.py) thousands of fuzzed rpc payloads are refused with a reason naming the
problem; the worker process stays up and starts the next run."""

from __future__ import annotations

import os
import random
import zipfile
from collections.abc import Iterator
from pathlib import Path

import pytest
import yaml  # type: ignore[import-untyped]

from realtime_worker import contract as c
from tests.helpers import start_args
from tests.security.worker_rig import running_rig
from tests.worker.conftest import Rig, write_cycle
from tests.worker.test_run import DONE

pytestmark = pytest.mark.timeout(240)
VEHICLE = "golf_gte_p2"


@pytest.fixture
def rig(tmp_path: Path) -> Iterator[Rig]:
    with running_rig(tmp_path) as r:
        yield r


def _start(rig: Rig, spec: dict[str, object], **args: object) -> c.RpcReply:
    return rig.call("start", {"spec": {"vehicle": VEHICLE, "pace": "offline", **spec}, **args})


def _still_serves(rig: Rig, tmp: Path) -> None:
    """The worker process is up and runs a short cycle to its end."""
    assert rig.worker.proc is not None and rig.worker.proc.poll() is None, rig.worker.log_text()
    run_id = rig.start_run(str(write_cycle(tmp / "after.csv", 6)))
    st = rig.wait_state(run_id, *DONE, timeout_s=90)
    assert st.state is c.RunState.FINISHED, st


def test_a_binary_file_as_cycle_is_refused_and_the_worker_stays_up(rig: Rig,
                                                                    tmp_path: Path) -> None:
    blob = random.Random(7).randbytes(4096)
    for text in (blob.decode("latin-1"), "time_s,speed_kmh\n0,0\n1\x00,0\n",
                 "time_s,speed_kmh\r0,0\n"):
        rep = _start(rig, {"cycle": "upload"}, cycle_csv=text)
        assert not rep.ok and rep.error is not None
        assert rep.error.code is c.ErrorCode.BAD_REQUEST, rep.error
        assert "uploaded cycle 'upload'" in rep.error.message, rep.error.message
    assert "not CSV text" in _start(rig, {"cycle": "upload"},
                                    cycle_csv=blob.decode("latin-1")).error.message  # type: ignore[union-attr]
    _still_serves(rig, tmp_path)


def test_a_garbage_or_non_conforming_fmu_is_refused_and_the_worker_stays_up(
        rig: Rig, tmp_path: Path) -> None:
    pytest.importorskip("fmpy")
    builder = pytest.importorskip("pythonfmu.builder")
    from tests.thermal.test_fmu_ice import FMU_SOURCE, GOOD

    mapping = tmp_path / "mapping.yaml"
    mapping.write_text(yaml.safe_dump(GOOD))
    garbage = tmp_path / "garbage.fmu"
    garbage.write_bytes(os.urandom(8192))
    src = tmp_path / "toy_engine.py"
    src.write_text(FMU_SOURCE)
    toy = Path(builder.FmuBuilder.build_FMU(src, dest=tmp_path))
    # the toy's modelDescription with no platform binary: fmpy fails only when it loads it
    stripped = tmp_path / "no_binary.fmu"
    with zipfile.ZipFile(toy) as zin, zipfile.ZipFile(stripped, "w") as zout:
        for item in zin.infolist():
            if not item.filename.startswith("binaries/"):
                zout.writestr(item, zin.read(item))
    for fmu, says in ((garbage, "not a readable FMU"), (stripped, "cannot start")):
        rep = rig.call("start", start_args("nedc", fmu_file=fmu, fmu_mapping_file=mapping,
                                           vehicle=VEHICLE, pace="offline", ice_model="fmu"))
        assert not rep.ok and rep.error is not None
        assert rep.error.code in (c.ErrorCode.REFUSED, c.ErrorCode.BAD_REQUEST), rep.error
        assert says in rep.error.message, rep.error.message
    assert not any((rig.data_dir / "runs").glob("*")) if (rig.data_dir / "runs").exists() \
        else True  # refused before anything was written
    _still_serves(rig, tmp_path)


def test_results_of_a_run_json_that_is_no_object_are_refused_not_internal(
        tmp_path: Path) -> None:
    from realtime_worker.runtime.results_server import ResultsServer

    (tmp_path / "r1").mkdir()
    (tmp_path / "r1" / "run.json").write_text("[1, 2]")
    reply = ResultsServer("virtual", tmp_path).answer(c.run_manifest_key("virtual", "r1"), None)
    err = c.decode_manifest_reply(reply)
    assert isinstance(err, c.RpcError) and err.code is c.ErrorCode.UNAVAILABLE, err
    assert "run.json holds no object" in err.message
