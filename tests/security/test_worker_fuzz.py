"""Fuzzed rpc and results queries against one real worker process over a real zenoh session
on loopback: every query is answered within the timeout, never with ``internal`` (a handler
bug), and the process stays up; afterwards it still runs a cycle to its end.

Cases: random bytes, random msgpack documents, and near-valid requests (the envelope with
random args, start specs made of the RunSpec's own fields with random values, uploaded cycle
text, parameter edits, stop reasons) on every method, unknown method names, the test-only
``inject_fault`` rpc and the results keys. Every other block of 500 cases meets a real-time
run the test keeps going (the run loop's command path); a fuzzed start that happens to be
valid starts one too.

``make test`` runs ``HEVBENCH_FUZZ_CASES`` cases (default 600); the 10,000-case run:
``HEVBENCH_FUZZ_CASES=10000 pytest -s tests/security/test_worker_fuzz.py``.
"""

from __future__ import annotations

import json
import os
import time
from collections import Counter
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import msgpack  # type: ignore[import-untyped]
import pytest
import zenoh

hypothesis = pytest.importorskip("hypothesis")
from hypothesis import HealthCheck, given, settings  # noqa: E402
from hypothesis import strategies as st  # noqa: E402

from realtime_worker import contract as c  # noqa: E402
from realtime_worker.contract.runspec import RunSpec  # noqa: E402
from realtime_worker.io import zenoh_auth  # noqa: E402
from realtime_worker.io.zenoh_config import ZenohSettings, build_config  # noqa: E402
from tests.helpers import free_port  # noqa: E402
from tests.security.worker_rig import running_rig  # noqa: E402
from tests.worker.conftest import BENCH, Rig, wait_until, write_cycle  # noqa: E402
from tests.worker.test_run import DONE  # noqa: E402

CASES = int(os.environ.get("HEVBENCH_FUZZ_CASES", "600"))
ANSWER_TIMEOUT_S = 10.0  # a query not answered within this is a hang
pytestmark = pytest.mark.timeout(max(300, CASES // 10 + 240))

_METHODS = [m.value for m in c.RpcMethod]
_SPEC_FIELDS = list(RunSpec.model_fields)
_CHUNK = st.text(alphabet="abcdefghijklmnopqrstuvwxyzABCDEFGHIJKLMNOPQRSTUVWXYZ0123456789_.-",
                 min_size=1, max_size=20)
_scalars = (st.none() | st.booleans() | st.integers(-2**63, 2**64 - 1)
            | st.floats(allow_nan=True, allow_infinity=True) | st.text(max_size=40)
            | st.binary(max_size=40))
_docs = st.recursive(_scalars, lambda kids: st.lists(kids, max_size=5)
                     | st.dictionaries(st.text(max_size=12) | st.integers(), kids, max_size=5),
                     max_leaves=20)
_csv = st.one_of(
    st.text(max_size=300),
    st.binary(max_size=300).map(lambda b: b.decode("latin-1")),
    st.lists(st.tuples(st.floats(-10, 5000), st.floats(-10, 300)), max_size=30).map(
        lambda rows: "time_s,speed_kmh\n" + "".join(f"{t},{v}\n" for t, v in rows)),
    st.just("time_s,speed_kmh\n0,0\n1,5\n2,10\n3,0\n"),
)
_spec = st.dictionaries(
    st.sampled_from(_SPEC_FIELDS) | st.text(max_size=10),
    st.one_of(_scalars, st.sampled_from(["nedc", "wltc_class3b@0:3", "upload", "golf_gte_p2",
                                         "offline", "accelerated", "realtime", "map",
                                         "thermal", "fmu", "simulated", "bench"]),
              st.dictionaries(st.text(max_size=20), _scalars, max_size=4)),
    max_size=8)
_args = st.one_of(
    st.fixed_dictionaries({"spec": _spec}, optional={
        "run_id": st.none() | st.text(max_size=40) | _CHUNK, "cycle_csv": _csv | _scalars}),
    st.fixed_dictionaries({}, optional={"reason": _scalars | st.text(max_size=200)}),
    st.fixed_dictionaries({}, optional={"names": st.none() | st.lists(st.text(max_size=30),
                                                                       max_size=5) | _scalars}),
    st.fixed_dictionaries({"values": st.dictionaries(
        st.text(max_size=30) | st.sampled_from(["soc_target", "driver_kp", "ice_on_power_w"]),
        _scalars, max_size=5) | _scalars}),
    st.fixed_dictionaries({"fault": st.sampled_from([f.value for f in c.FaultKind])
                           | _scalars}),
    _docs,
)
_envelope = st.fixed_dictionaries(
    {"args": _args}, optional={"v": st.just(1) | _scalars, "caller": _scalars | _CHUNK,
                               st.text(max_size=8): _scalars}).map(
    lambda d: {"v": 1, **d} if "v" not in d else d)


def _packed(obj: Any) -> bytes:
    try:
        return msgpack.packb(obj, use_bin_type=True)  # type: ignore[no-any-return]
    except (TypeError, ValueError, OverflowError):
        return b"\xc1"  # msgpack's never-used byte


_payload = st.one_of(st.binary(max_size=300), _docs.map(_packed), _envelope.map(_packed),
                     st.just(b""))
_rpc_key = st.one_of(st.sampled_from(_METHODS) .map(lambda m: f"rpc/{m}"),
                     st.sampled_from(_METHODS + ["inject_fault"]).map(lambda m: f"rpc/{m}"),
                     _CHUNK.map(lambda m: f"rpc/{m}"), st.just("rpc/*"), st.just("rpc/**"))
_runs_key = st.one_of(
    st.tuples(_CHUNK, st.sampled_from(["manifest", "files/recording.mf4", "files/run.json",
                                       "files/events.json", "files/journal.bin", "x/y/z"])
              ).map(lambda t: f"runs/{t[0]}/{t[1]}"),
    _CHUNK.map(lambda x: f"runs/{x}"), st.just("runs/**"))
CASE = st.tuples(st.one_of(_rpc_key, _runs_key), _payload)


class Fuzzer:
    """One raw zenoh session to the worker's own listen endpoint; counts what came back."""

    def __init__(self, rig: Rig) -> None:
        self.rig = rig
        self.session = zenoh.open(build_config(ZenohSettings(
            connect=(f"tcp/127.0.0.1:{rig.worker_port}",),
            listen=(f"tcp/127.0.0.1:{free_port()}",),
            # as a backend: the worker's own port takes backend identities only
            **zenoh_auth.identity_settings(rig.creds / "backend"))))
        # routed to the worker before the first case (slow on a loaded machine)
        wait_until(lambda: any(r.ok is not None for r in self.session.get(
            c.schema_key(BENCH), timeout=2.0)), 60.0, "a zenoh route to the worker")
        self.n = 0
        self.codes: Counter[str] = Counter()
        self.max_answer_s = 0.0
        self.during_run = 0  # cases sent while a run was active (counted per block of 50)
        self.runs_started = 0

    def query(self, suffix: str, payload: bytes) -> None:
        key = f"hevbench/{BENCH}/{suffix}"
        t0 = time.monotonic()
        replies = list(self.session.get(key, payload=payload or None,
                                        timeout=ANSWER_TIMEOUT_S))
        took = time.monotonic() - t0
        self.n += 1
        self.max_answer_s = max(self.max_answer_s, took)
        oks = [r.ok.payload.to_bytes() for r in replies if r.ok is not None]
        assert oks, f"no answer to {key} within {ANSWER_TIMEOUT_S} s ({took:.1f} s): " \
                    f"{payload[:80]!r}"
        for data in oks:
            code = _code(suffix, data)
            self.codes[code] += 1
            assert code != c.ErrorCode.INTERNAL.value, (key, payload[:200], data[:400])
        if self.n % 50 == 0:
            assert self.rig.worker.proc is not None
            assert self.rig.worker.proc.poll() is None, self.rig.worker.log_text()[-3000:]
            self.keep_a_run_going()

    def keep_a_run_going(self) -> None:
        """Every other block of cases meets a real-time run (the loop's command path): a
        fuzzed abort, stop or pause that ended it is followed by a new one."""
        st = self.rig.col.last_status()
        active = st is not None and st.state in (c.RunState.RUNNING, c.RunState.PAUSED)
        self.during_run += 50 if active else 0
        if not active and (self.n // 500) % 2 == 1:
            self.rig.call("reset")
            rep = self.rig.call("start", {"spec": {"cycle": "nedc", "pace": "realtime"}})
            assert rep.ok, rep.error
            self.runs_started += 1


def _code(suffix: str, data: bytes) -> str:
    """'ok' or the error code of a reply."""
    if suffix.startswith("rpc/"):
        rep = c.decode_reply(data)
        return "ok" if rep.ok else rep.error.code.value  # type: ignore[union-attr]
    got = c.decode_chunk_reply(data) if "/files/" in suffix else None
    if got is None:
        try:
            got = c.decode_manifest_reply(data)
        except c.ContractError:
            got = c.decode_chunk_reply(data)
    return got.code.value if isinstance(got, c.RpcError) else "ok"


@pytest.fixture(scope="module")
def fuzz(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Fuzzer]:
    tmp = tmp_path_factory.mktemp("fuzz")
    with running_rig(tmp) as rig:
        f = Fuzzer(rig)
        try:
            yield f
        finally:
            f.session.close()


@settings(max_examples=CASES, deadline=None, database=None, derandomize=False,
          suppress_health_check=list(HealthCheck))
@given(case=CASE)
def _fuzz_case(fz: Fuzzer, case: tuple[str, bytes]) -> None:
    fz.query(*case)


def test_fuzzed_requests_never_kill_or_hang_the_worker(fuzz: Fuzzer, tmp_path: Path) -> None:
    t0 = time.monotonic()
    _fuzz_case(fuzz)
    wall = time.monotonic() - t0
    rig = fuzz.rig
    assert rig.worker.proc is not None and rig.worker.proc.poll() is None
    summary = {"cases": fuzz.n, "wall_s": round(wall, 1), "max_answer_s": round(
        fuzz.max_answer_s, 3), "replies": dict(fuzz.codes), "worker_deaths": 0, "hangs": 0,
        "cases_during_a_run": fuzz.during_run, "runs_started_by_the_test": fuzz.runs_started}
    print("fuzz summary:", json.dumps(summary))
    assert fuzz.n >= CASES
    # still a working worker: end whatever run the fuzz started, then drive a short cycle
    rig.call("abort", {"reason": "fuzz done"})
    rig.call("reset")
    run_id = rig.start_run(str(write_cycle(tmp_path / "after.csv", 6)))
    assert rig.wait_state(run_id, *DONE, timeout_s=90).state is c.RunState.FINISHED
