"""The worker's command registry takes its states from the supervisor's TRANSITIONS: in every
state (armed included, which no status shows: a worker's start arms and starts in one
command) an rpc method is taken exactly where the supervisor takes its command. The worker
process itself is checked state by state in tests/worker/test_allowed_commands.py."""

from __future__ import annotations

import pytest

from realtime_worker import contract as c
from realtime_worker.runtime.commands import CHECKED_AS, states_for
from realtime_worker.runtime.supervisor import RunState, Supervisor
from tests.runtime.test_supervisor import FakeTarget, drive_to


def test_every_rpc_method_is_registered() -> None:
    assert set(CHECKED_AS) == set(c.RpcMethod)
    assert states_for(None) == frozenset(RunState)


@pytest.mark.parametrize("state", list(RunState))
def test_registry_states_are_the_supervisors(state: RunState) -> None:
    for method, cmd in CHECKED_AS.items():
        if cmd is None:
            continue
        sup = Supervisor(FakeTarget(speed_rad_s=1.0), ramp_rate_rad_s2=1.0)
        drive_to(sup, state)
        assert (state in states_for(cmd)) == sup.command(cmd).ok, (state, method)


def test_armed_takes_reset_and_abort() -> None:
    taken = {m for m, cmd in CHECKED_AS.items()
             if cmd is not None and RunState.ARMED in states_for(cmd)}
    assert taken == {c.RpcMethod.RESET, c.RpcMethod.ABORT}
