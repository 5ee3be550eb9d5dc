"""Shared fixtures: the default vehicles and whole-cycle runs (computed once per session)."""

from __future__ import annotations

from dataclasses import replace
from typing import Any

import pytest

from realtime_worker.io.cycle_files import load_cycle
from realtime_worker.io.vehicle_files import DEFAULT_VEHICLE, VEHICLES_DIR, load_vehicle
from realtime_worker.model.params import VehicleParams
from realtime_worker.offline.simulate import RunOutput, run_cycle

CONVENTIONAL = VEHICLES_DIR / "golf_tsi_conventional.yaml"


@pytest.fixture(scope="session")
def hev() -> VehicleParams:
    return load_vehicle(DEFAULT_VEHICLE)


@pytest.fixture(scope="session")
def conv() -> VehicleParams:
    return load_vehicle(CONVENTIONAL)


_RUNS: dict[tuple[str, str, float | None], RunOutput] = {}


def cycle_run(vp: VehicleParams, cycle: str, soc_init: float | None = None,
              t0: float | None = None, t1: float | None = None) -> RunOutput:
    key = (vp.name, f"{cycle}[{t0}:{t1}]", soc_init)
    if key not in _RUNS:
        c = load_cycle(cycle)
        if t0 is not None and t1 is not None:
            c = c.slice(t0, t1)
        v = vp if soc_init is None else replace(vp, soc_init=soc_init)
        _RUNS[key] = run_cycle(v, c, 0.001, output_rate_hz=100.0)
    return _RUNS[key]


@pytest.fixture(scope="session")
def runs() -> Any:
    return cycle_run
