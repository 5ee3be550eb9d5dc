"""Telemetry batch encoding: msgpack of lists vs raw little-endian float32 / float64 arrays.

Run: ``PYTHONPATH=. /work/venv/bin/python benchmarks/telemetry_encoding.py [--repeat 2000]``

One batch = 20 samples (20 ms at 1 kHz, sent at 50 Hz) x 60 channels. Each variant is a full
message (the envelope fields of ``contract.TelemetryBatch`` plus the values):

- ``msgpack_lists``: values as a list of rows of Python floats (msgpack float64 each, 9 bytes);
- ``raw_f4`` / ``raw_f8``: values as one msgpack ``bin`` of row-major little-endian float32 /
  float64 (``contract.encode_telemetry``); decoding is ``np.frombuffer``, no per-value work.

Encode starts from the (20 x 60) float64 array the worker holds; decode ends with a (20 x 60)
numpy array, which is what the backend's Rerun bridge (``send_columns``) wants.

Choice: raw float32 (``"<f4"``). Measured here (2 shared cores, 2026-12-13 06:07 UTC, two runs:
repeat 2000 and repeat 5000; the second under load from other jobs):

    variant         bytes   enc p50  enc p99   dec p50  dec p99   (us)
    msgpack_lists   11001   49-50    90        60-63    74-118
    raw_f4           4960    6-11     9-21     10-15    20-31
    raw_f8           9760    6-10    10-20     10-17    21-35

float32 halves the bytes of float64 at the same cost, and is 4-8x cheaper than msgpack lists
(no per-value Python objects on either side).
Its 24-bit mantissa (relative resolution 6e-8) is far finer than any plotted signal needs; model
time is not a channel but ``t0_s`` (float64) + ``dt_s``, and the lossless 1 kHz record is the
recorder's MDF4, not telemetry. float64 stays available (``dtype`` field) for channels where it
matters.

The script also prints the loop-side cost of ``WorkerTransport.offer_telemetry`` (copy of one
60-channel row into the batch buffer, hand-off every 20 rows; transport not started, so no
zenoh I/O). Measured 2026-12-13: ndarray row p50 1.2 us, p99 3.6 us; list row p50 3.7 us,
p99 7.4 us (the max, ~12 ms, was the shared machine preempting the process, not the code).
"""

from __future__ import annotations

import argparse
import time
from collections.abc import Callable

import msgpack  # type: ignore[import-untyped]
import numpy as np

from realtime_worker.contract import TelemetryBatch, decode_telemetry, encode_telemetry

N_SAMPLES, N_CHANNELS = 20, 60


def _envelope() -> dict[str, object]:
    return {"v": 1, "stream": "0123456789abcdef", "seq": 123456, "run_id": "run-20261213-0001",
            "t0_s": 812.345, "dt_s": 0.001, "decimation": 1, "schema_hash": "0123456789abcdef"}


def _variants(x: np.ndarray) -> dict[str, tuple[Callable[[], bytes], Callable[[bytes], object]]]:
    def lists_enc() -> bytes:
        return msgpack.packb({**_envelope(), "values": x.tolist()}, use_bin_type=True)  # type: ignore[no-any-return]

    def lists_dec(b: bytes) -> object:
        return np.asarray(msgpack.unpackb(b, raw=False)["values"], dtype=np.float64)

    def raw(dtype: type) -> tuple[Callable[[], bytes], Callable[[bytes], object]]:
        def enc() -> bytes:
            return encode_telemetry(TelemetryBatch(
                "0123456789abcdef", 123456, "run-20261213-0001", 812.345, 0.001, 1,
                "0123456789abcdef", x.astype(dtype)))

        def dec(b: bytes) -> object:
            return decode_telemetry(b).values

        return enc, dec

    return {"msgpack_lists": (lists_enc, lists_dec), "raw_f4": raw(np.float32),
            "raw_f8": raw(np.float64)}


def _time_us(fn: Callable[[], object], repeat: int) -> np.ndarray:
    out = np.empty(repeat)
    for i in range(repeat):
        t = time.perf_counter_ns()
        fn()
        out[i] = (time.perf_counter_ns() - t) / 1e3
    return out


def offer_cost(repeat: int) -> None:
    from realtime_worker import contract as c
    from realtime_worker.io.zenoh_config import ZenohSettings
    from realtime_worker.runtime.transport import WorkerTransport

    schema = c.Schema(tuple(c.ChannelDef(f"ch{i}", "1", 0, 1) for i in range(N_CHANNELS)))
    w = WorkerTransport("bench", ZenohSettings.worker_default(), lambda r: c.reply_ok(), schema)
    row = np.random.default_rng(0).random(N_CHANNELS)
    for name, r in (("ndarray row", row), ("list row", row.tolist())):
        t = np.empty(repeat * 10)
        for i in range(t.size):
            t0 = time.perf_counter_ns()
            w.offer_telemetry(i * 1e-3, r)
            t[i] = time.perf_counter_ns() - t0
            while w._full:  # stands in for the publisher thread returning buffers
                w._free.append(w._full.popleft()[4])
        print(f"offer_telemetry {N_CHANNELS} ch, {name}: p50 {np.median(t) / 1e3:.2f} us, "
              f"p99 {np.percentile(t, 99) / 1e3:.2f} us, max {t.max() / 1e3:.1f} us")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=2000)
    args = ap.parse_args()
    rng = np.random.default_rng(0)
    x = rng.normal(100.0, 50.0, (N_SAMPLES, N_CHANNELS))
    print(f"{'variant':14s} {'bytes':>6s}  {'enc p50':>7s} {'enc p99':>8s}  {'dec p50':>8s} "
          f"{'dec p99':>8s}   (us, {N_SAMPLES}x{N_CHANNELS}, repeat {args.repeat})")
    for name, (enc, dec) in _variants(x).items():
        blob = enc()
        got = np.asarray(dec(blob))
        tol = 1e-6 if name == "raw_f4" else 0.0
        assert got.shape == x.shape and np.allclose(got, x, rtol=tol, atol=0), name
        te = _time_us(enc, args.repeat)
        td = _time_us(lambda: dec(blob), args.repeat)  # noqa: B023 - used inside the loop body
        print(f"{name:14s} {len(blob):6d}  {np.median(te):7.1f} {np.percentile(te, 99):8.1f}  "
              f"{np.median(td):8.1f} {np.percentile(td, 99):8.1f}")
    offer_cost(args.repeat)


if __name__ == "__main__":
    main()
