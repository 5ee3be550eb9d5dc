"""Parameter edits against the real backend and the real worker (virtual bench): an integer
beyond 64 bits is a 422 naming the parameter (it was a 500: the batch could not be encoded),
and an inverted SOC hysteresis (on 0.9, off 0.1) is refused by the backend (422) and, sent
to the worker directly over zenoh, by the worker too; nothing changes."""

from __future__ import annotations

import pytest

from tests.backend.conftest import REAL_BENCH, Backend, backend  # noqa: F401

pytestmark = pytest.mark.timeout(180)
URL = f"/api/benches/{REAL_BENCH}/params"


def _values(b: Backend) -> dict[str, object]:
    r = b.client.get(URL, headers=b.viewer)
    assert r.status_code == 200, r.text
    return {p["name"]: p["value"] for p in r.json()["parameters"]}


def test_huge_integer_and_inverted_hysteresis_are_422(backend: Backend) -> None:  # noqa: F811
    backend.start_real_worker()
    c, before = backend.client, _values(backend)
    for value in (10**30, -(10**25), 2**63):
        r = c.patch(URL, headers=backend.operator, json={"values": {"soc_edrive_min": value}})
        assert r.status_code == 422, (value, r.text)
        (err,) = r.json()["detail"]
        assert err["loc"] == ["body", "values", "soc_edrive_min"], err
        assert f"an integer of {len(str(abs(value)))} digits is out of the 64-bit range" \
            in err["msg"], err
    r = c.patch(URL, headers=backend.operator,
                json={"values": {"soc_load_increase_on": 0.9, "soc_load_increase_off": 0.1}})
    assert r.status_code == 422, r.text
    refused = r.json()["detail"]["refused"]
    assert set(refused) == {"soc_load_increase_on", "soc_load_increase_off"}, refused
    assert "soc_load_increase_on = 0.9 is above soc_load_increase_off = 0.1" in \
        refused["soc_load_increase_on"]
    # one side of the pair against the value in force (off = 0.52 on this vehicle)
    r = c.patch(URL, headers=backend.operator, json={"values": {"soc_load_increase_on": 0.9}})
    assert r.status_code == 422 and "is above soc_load_increase_off" in r.text, r.text
    assert _values(backend) == before
    # a raw set_params to the worker, past the backend's check: the worker's own refusal
    link = c.app.state.services.link  # type: ignore[attr-defined]
    reply = link.call(REAL_BENCH, "set_params",
                      {"values": {"soc_load_increase_on": 0.9, "soc_load_increase_off": 0.1}},
                      5.0, caller="test")
    text = str(reply)
    assert "is above soc_load_increase_off" in text, text
    assert _values(backend) == before
    # a consistent pair is accepted
    r = c.patch(URL, headers=backend.operator,
                json={"values": {"soc_load_increase_on": 0.4, "soc_load_increase_off": 0.45}})
    assert r.status_code == 200, r.text
