"""The zenoh contract between a realtime worker and the backend: keys and payloads.

Boundary: pure data and (de)serialisation, no I/O, no zenoh import, no clocks. Both sides import
this module; no other file builds key expressions or msgpack payloads.

Keys (``{bench}`` matches ``[a-z0-9_-]{1,32}``)::

    hevbench/{bench}/alive          liveliness token of the worker
    hevbench/{bench}/status         Status, on change and at 2 Hz
    hevbench/{bench}/telemetry      TelemetryBatch, 50 Hz
    hevbench/{bench}/events         Event
    hevbench/{bench}/schema         queryable -> Schema
    hevbench/{bench}/rpc/{method}   queryables -> RpcReply

Every payload is a msgpack map with ``"v": 1``. Decoding is strict: malformed msgpack, a wrong
or missing version, a missing or unknown field, or a wrong type raises ``ContractError`` naming
the payload and the field. Telemetry values travel as raw little-endian float32 (default) or
float64 arrays, row-major (n_samples x n_channels); channel names travel once, in the Schema,
and every batch carries the schema hash (see ``benchmarks/telemetry_encoding.py`` for why).

Beside the messages: ``ids`` (the bench-name rule and the run-id format), ``ecu_params`` (the
ICE-ECU parameters the worker publishes and the virtual bench's ECU enforces) and ``units``
(unit factors), each the one definition for worker, bench and backend.
"""

from ._codec import VERSION, ContractError, ParamValue
from .ids import BENCH_RE, RUN_ID_RE, new_run_id, validate_bench
from .keys import (
    PREFIX,
    RpcMethod,
    Topic,
    alive_key,
    bench_from_key,
    events_key,
    method_from_key,
    parse_method,
    raw_rpc_key,
    rpc_key,
    rpc_wildcard,
    schema_key,
    status_key,
    telemetry_key,
    wildcard,
)
from .payloads import (
    ChannelDef,
    Event,
    EventKind,
    LoopStats,
    ParamDef,
    ParamType,
    RunState,
    Schema,
    Severity,
    Status,
    TelemetryBatch,
    decode_event,
    decode_schema,
    decode_status,
    decode_telemetry,
    encode_event,
    encode_schema,
    encode_status,
    encode_telemetry,
    param_edited,
    param_value_problem,
    schema_hash,
)
from .rpc import (
    FAULT_METHOD,
    MAX_RPC_BYTES,
    ErrorCode,
    FaultKind,
    GetParamsArgs,
    IceModel,
    IceSource,
    NoArgs,
    Pace,
    RpcArgs,
    RpcError,
    RpcReply,
    RpcRequest,
    SetParamsArgs,
    StartArgs,
    StopArgs,
    decode_fault_request,
    decode_reply,
    decode_request,
    encode_fault_request,
    encode_reply,
    encode_request,
    make_request,
    reply_error,
    reply_ok,
)

__all__ = [
    "BENCH_RE",
    "ChannelDef",
    "ContractError",
    "ErrorCode",
    "FAULT_METHOD",
    "FaultKind",
    "Event",
    "EventKind",
    "GetParamsArgs",
    "IceModel",
    "IceSource",
    "LoopStats",
    "MAX_RPC_BYTES",
    "NoArgs",
    "PREFIX",
    "Pace",
    "ParamDef",
    "ParamType",
    "param_edited",
    "param_value_problem",
    "ParamValue",
    "RpcArgs",
    "RpcError",
    "RpcMethod",
    "RpcReply",
    "RpcRequest",
    "RunState",
    "RUN_ID_RE",
    "Schema",
    "SetParamsArgs",
    "Severity",
    "StartArgs",
    "Status",
    "StopArgs",
    "TelemetryBatch",
    "Topic",
    "VERSION",
    "alive_key",
    "bench_from_key",
    "decode_event",
    "decode_fault_request",
    "decode_reply",
    "decode_request",
    "decode_schema",
    "decode_status",
    "decode_telemetry",
    "encode_event",
    "encode_fault_request",
    "encode_reply",
    "encode_request",
    "encode_schema",
    "encode_status",
    "encode_telemetry",
    "events_key",
    "make_request",
    "method_from_key",
    "new_run_id",
    "parse_method",
    "reply_error",
    "reply_ok",
    "raw_rpc_key",
    "rpc_key",
    "rpc_wildcard",
    "schema_hash",
    "schema_key",
    "status_key",
    "telemetry_key",
    "validate_bench",
    "wildcard",
]
