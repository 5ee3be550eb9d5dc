"""Shared helpers for the zenoh tests: free loopback ports, deadline waits, a sample schema."""

from __future__ import annotations

import time
from collections.abc import Callable, Iterator

import pytest

from backend.zenoh_link import ZenohLink
from realtime_worker import contract as c
from realtime_worker.io.zenoh_config import ZenohSettings
from tests.helpers import free_port

SCHEMA = c.Schema(
    channels=(
        c.ChannelDef("speed_m_s", "m/s", 0.0, 70.0),
        c.ChannelDef("soc", "1", 0.0, 1.0),
        c.ChannelDef("ice_torque_nm", "N*m", -50.0, 450.0),
    ),
    parameters=(
        c.ParamDef("soc_target", c.ParamType.FLOAT, "1", 0.2, 0.9, True, "hev_ecu", 0.6),
        c.ParamDef("driver_kp", c.ParamType.FLOAT, "1/s", 0.0, 10.0, True, "driver", 2.0),
        c.ParamDef("gearbox", c.ParamType.ENUM, "", None, None, False, "vehicle", "dct",
                   ("simple", "dct")),
    ),
)




def wait_until(pred: Callable[[], bool], timeout_s: float = 5.0, what: str = "condition") -> None:
    deadline = time.monotonic() + timeout_s
    while not pred():
        if time.monotonic() > deadline:
            raise AssertionError(f"timed out after {timeout_s} s waiting for {what}")
        time.sleep(0.005)


def backend_settings(port: int) -> ZenohSettings:
    return ZenohSettings.backend_default(listen=[f"tcp/127.0.0.1:{port}"])


def worker_settings(backend_port: int, listen_port: int | None = None) -> ZenohSettings:
    return ZenohSettings.worker_default(
        connect=[f"tcp/127.0.0.1:{backend_port}"],
        listen=[f"tcp/127.0.0.1:{listen_port or free_port()}"])


@pytest.fixture
def backend_port() -> int:
    return free_port()


@pytest.fixture
def link(backend_port: int) -> Iterator[ZenohLink]:
    lk = ZenohLink(backend_settings(backend_port))
    lk.start()
    try:
        yield lk
    finally:
        lk.stop()
