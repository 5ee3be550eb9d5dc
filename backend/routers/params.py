"""/api/benches/{bench}/params and /audit: read definitions + values, edit, audit trail.

A batch is all or nothing. A value the definitions rule out (unknown name, wrong type, out of
range, not a choice; ``contract.param_value_problem``, the worker's own rule) is the caller's
error, 422 with a message naming the parameter, the value and what it allows; a refusal for
any other reason (frozen during a run, ICE-ECU refused over CAN) is a conflict, 409. The
batch is sent to the worker in both cases, so its refusal is recorded with the run.

A reset (POST .../params/reset) is such a batch with the vehicle's defaults (from the worker's
schema); a value differing from its default is `edited` (``contract.param_edited``, the rule
the worker records a run's edited values with): the worker carries it into the next runs.

Every edit, accepted or refused, is written to the audit trail with who, when, bench, run,
old and new value and the reason. Old and new are the worker's acknowledged values from its
set_params reply (``changes``): the value in force when the edit reached the step boundary,
and the applied (or, refused, the attempted) value. Only when the worker sends no record for a
name (no answer, a worker that sends none) does the old value come from the schema read just
before the call.
"""

from __future__ import annotations

from typing import Annotated, Any

from fastapi import APIRouter, HTTPException, Path, Query, status

from backend.deps import Operator, Services, ServicesDep, Viewer, checked_name
from backend.link import as_dict
from backend.rpc import call, error_of, http_status_of, require_bench, require_lock
from backend.schemas import (
    AuditOut,
    ParamChangeOut,
    ParamOut,
    ParamPatchIn,
    ParamPatchOut,
    ParamResetIn,
    ParamsOut,
)
from realtime_worker import contract as c

router = APIRouter(prefix="/api/benches", tags=["parameters"])
BenchName = Annotated[str, Path(min_length=1, max_length=64)]


def _definitions(svc: Services, bench: str) -> list[dict[str, Any]]:
    try:
        schema = as_dict(svc.link.get_schema(bench, svc.settings.rpc_timeout_s))
    except Exception as exc:  # LinkError (no answer) or ContractError (bad answer)
        raise HTTPException(status.HTTP_503_SERVICE_UNAVAILABLE,
                            f"no schema from bench {bench!r}: {exc}") from exc
    params = schema.get("parameters") or []
    if isinstance(params, dict):
        return [{"name": k, **as_dict(v)} for k, v in params.items()]
    return [as_dict(p) for p in params]


def _values(svc: Services, bench: str) -> dict[str, Any]:
    result = call(svc, bench, "get_params", {})
    if isinstance(result, dict) and "values" not in result:
        return dict(result)
    result = as_dict(result)
    values = result.get("values", result)
    return dict(values) if isinstance(values, dict) else {}


@router.get("/{bench}/params", response_model=ParamsOut)
def get_params(bench: BenchName, _: Viewer, svc: ServicesDep) -> ParamsOut:
    require_bench(svc, checked_name(bench, "bench"))
    values = _values(svc, bench)
    out = []
    for d in _definitions(svc, bench):
        name = str(d["name"])
        value = values.get(name, d.get("value"))
        out.append(ParamOut(
            name=name, type=str(d["type"]) if d.get("type") is not None else None,
            unit=d.get("unit"), lo=d.get("lo"), hi=d.get("hi"),
            live=bool(d.get("live", False)), group=d.get("group"),
            choices=list(d.get("choices") or ()), value=value, default=d.get("default"),
            edited=_edited(d.get("default"), value),
            description=str(d.get("description") or "")))
    return ParamsOut(bench=bench, parameters=out)


def _edited(default: Any, value: Any) -> bool:
    return value is not None and c.param_edited(default, value)


def _num(x: Any) -> str:
    return f"{x:g}" if isinstance(x, float) else str(x)


def allowed_values(d: dict[str, Any]) -> str:
    """What a parameter accepts, as its definition (the worker's schema) states it."""
    t = str(d.get("type") or "")
    unit = f" {d['unit']}" if d.get("unit") not in (None, "", "1") else ""
    if t == "bool":
        return "true or false"
    if t == "enum":
        return f"one of {list(d.get('choices') or ())}"
    kind = "an integer" if t == "int" else "a number"
    lo, hi = d.get("lo"), d.get("hi")
    if lo is None and hi is None:
        return f"{kind}{unit}".strip()
    if hi is None:
        return f"{kind} >= {_num(lo)}{unit}"
    if lo is None:
        return f"{kind} <= {_num(hi)}{unit}"
    return f"{kind} from {_num(lo)} to {_num(hi)}{unit}"


def value_problems(defs: dict[str, dict[str, Any]], values: dict[str, Any]) -> dict[str, str]:
    """Per parameter, why its value cannot be right (unknown name, wrong type, out of range,
    not a choice), with the allowed values, or, all fitting, which cross-field rule the
    batch breaks with the values in force (``contract.param_order_problems``); empty when
    every value fits.
    The same rule as the worker's (``contract.param_value_problem``), so a value the backend
    passes is not refused by the worker for its value."""
    out: dict[str, str] = {}
    for name, value in values.items():
        d = defs.get(name)
        if d is None:
            known = ", ".join(sorted(defs)) or "none"
            out[name] = f"unknown parameter {name!r} (value {value!r}); known: {known}"
            continue
        why = c.param_value_problem(str(d.get("type") or ""), d.get("lo"), d.get("hi"),
                                    str(d.get("unit") or ""), d.get("choices") or (), value)
        if why:
            out[name] = f"{name} = {value!r}: {why}; allowed: {allowed_values(d)}"
    if not out:
        in_force = {name: d.get("value") for name, d in defs.items()}
        out.update(c.param_order_problems({**in_force, **values}, values))
    return out


@router.patch("/{bench}/params", response_model=ParamPatchOut, responses={
    409: {"description": "refused by the bench: bench locked by another operator, a frozen "
                         "(live=false) parameter during a run, the ICE-ECU refused over CAN, "
                         "or the worker did not apply it; body as 200 plus the reasons"},
    422: {"description": "bad value (unknown parameter, wrong type, out of range, not a "
                         "choice): the batch is refused whole, nothing applied; `message` "
                         "names each parameter, its value and the allowed range and unit; "
                         "body as 200 plus `refused` per parameter"}})
def patch_params(bench: BenchName, body: ParamPatchIn, user: Operator,
                 svc: ServicesDep) -> ParamPatchOut:
    """Edit parameters as one batch (all or nothing)."""
    require_bench(svc, checked_name(bench, "bench"))
    require_lock(svc, bench, user.username)
    defs = {str(d["name"]): d for d in _definitions(svc, bench)}
    return _edit(svc, bench, user.username, defs, dict(body.values))


@router.post("/{bench}/params/reset", response_model=ParamPatchOut, responses={
    409: {"description": "refused by the bench (as PATCH .../params): e.g. a frozen "
                         "parameter during a run; nothing reset"},
    422: {"description": "an unknown parameter, or one whose default the worker does not "
                         "state"}})
def reset_params(bench: BenchName, user: Operator, svc: ServicesDep,
                 body: ParamResetIn | None = None) -> ParamPatchOut:
    """Put parameters back to the vehicle's defaults, as one batch (all or nothing): the
    ones named, or (no body, or names null) every edited one. The next runs then start
    from the defaults. Audited like any edit."""
    require_bench(svc, checked_name(bench, "bench"))
    require_lock(svc, bench, user.username)
    defs = {str(d["name"]): d for d in _definitions(svc, bench)}
    values = _values(svc, bench)
    names = body.names if body is not None and body.names is not None else [
        n for n, d in defs.items() if _edited(d.get("default"), values.get(n, d.get("value")))]
    unknown = [n for n in names if n not in defs]
    if unknown:
        raise HTTPException(status.HTTP_422_UNPROCESSABLE_CONTENT,
                            f"unknown parameter(s) {unknown}; known: {', '.join(sorted(defs))}")
    no_default = [n for n in names if defs[n].get("default") is None]
    if no_default:
        raise HTTPException(status.HTTP_422_UNPROCESSABLE_CONTENT,
                            f"bench {bench!r} states no default for {no_default}")
    if not names:
        run_id = _run_id(svc, bench)
        return ParamPatchOut(bench=bench, run_id=run_id, accepted={}, refused={})
    return _edit(svc, bench, user.username, defs, {n: defs[n]["default"] for n in names})


def _run_id(svc: Services, bench: str) -> str | None:
    view = svc.fleet.view(bench)
    return str(view.status["run_id"]) if view and view.status.get("run_id") else None


def _edit(svc: Services, bench: str, username: str, defs: dict[str, dict[str, Any]],
          values: dict[str, Any]) -> ParamPatchOut:
    """One batch to the worker, audited edit by edit; raises 422/409 when refused."""
    run_id = _run_id(svc, bench)
    # Checked here with the worker's own rule, for the status code and a message naming the
    # allowed values; the batch still goes to the worker as sent, which refuses it whole and
    # records every attempt (run events, MDF4): the audit keeps its old/new values.
    invalid = value_problems(defs, values)
    refused: dict[str, str] = {}
    to_send = dict(values)  # unknown names too: the worker refuses the batch whole
    accepted: dict[str, Any] = {}
    http_status = status.HTTP_409_CONFLICT
    # The worker's own record of each edit (old value in force, new value applied or
    # attempted); the schema's value is only the fallback for a worker that sends none.
    changes: dict[str, dict[str, Any]] = {}
    reply = as_dict(svc.link.call(bench, "set_params", {"values": to_send},
                                  svc.settings.rpc_timeout_s, caller=username))
    err = error_of(reply)
    if err is not None:
        # the worker's code decides: a value problem only it saw (bad_request) is 422,
        # timeout 504, ..., a refusal (state, lock, frozen) 409
        http_status = http_status_of(err[0])
        refused.update({n: f"{err[0]}: {err[1]}" for n in to_send})
    else:
        result = as_dict(reply.get("result"))
        changes = {str(k): as_dict(v) for k, v in as_dict(result.get("changes")).items()}
        worker_refused = {str(k): str(v) for k, v in
                          as_dict(result.get("refused")).items()}
        refused.update(worker_refused)
        acked = as_dict(result.get("accepted")) if "accepted" in result else {
            n: v for n, v in to_send.items() if n not in worker_refused}
        accepted.update(acked)
    out_changes: list[ParamChangeOut] = []
    for name, value in values.items():
        ch = changes.get(name, {})
        ok = name in accepted
        if not ok and name in invalid:  # the same check, plus what the parameter allows
            refused[name] = invalid[name]
        if not ok and name not in refused:  # valid alone, refused with its batch
            refused[name] = str(ch.get("reason") or "not applied by the worker")
        d = defs.get(name, {})
        row = ParamChangeOut(
            name=name, old=ch["old"] if "old" in ch else d.get("value"),
            new=accepted[name] if ok else ch.get("new", value),
            unit=ch.get("unit", d.get("unit")), accepted=ok,
            reason=None if ok else refused.get(name))
        svc.repo.audit(username=username, bench=bench, run_id=run_id, name=name,
                       old=row.old, new=row.new, accepted=ok, reason=row.reason)
        out_changes.append(row)
    out = ParamPatchOut(bench=bench, run_id=run_id, accepted=accepted, refused=refused,
                        changes=out_changes)
    if refused and invalid:  # the caller's values are wrong: not a conflict
        raise HTTPException(status.HTTP_422_UNPROCESSABLE_CONTENT,
                            {**out.model_dump(), "message": "; ".join(invalid.values())})
    if refused:
        raise HTTPException(http_status, out.model_dump())
    return out


@router.get("/{bench}/audit", response_model=list[AuditOut])
def audit(bench: BenchName, _: Viewer, svc: ServicesDep,
          limit: Annotated[int, Query(ge=1, le=500)] = 100,
          offset: Annotated[int, Query(ge=0)] = 0) -> list[AuditOut]:
    checked_name(bench, "bench")
    return [AuditOut(**row) for row in svc.repo.audit_trail(bench, limit, offset)]
