"""The compiled model (mypyc, setup.py) is the one the suite runs, and it computes exactly
what the Python source computes: the same summary and the same samples, bit for bit, on cycle
slices of the P2 (map and thermal ICE) and the series hybrid."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pyarrow as pa
import pyarrow.parquet as pq
import pytest

import realtime_worker
import realtime_worker.model.simulation as simulation

ROOT = Path(__file__).resolve().parents[2]
PURE = os.environ.get("HEVBENCH_PURE_PYTHON") == "1"
# what only the machine decides
NOT_MODEL = {"wall_time_s", "realtime_factor", "model_build"}


@pytest.mark.skipif(PURE, reason="HEVBENCH_PURE_PYTHON=1: the source on purpose")
def test_the_suite_runs_the_compiled_model() -> None:
    assert realtime_worker.model_build() == "compiled"
    assert Path(str(simulation.__file__)).suffix == ".so", simulation.__file__


def _simulate(out: Path, pure: bool, *args: str) -> tuple[dict[str, object], pa.Table]:
    env = {k: v for k, v in os.environ.items() if k != "HEVBENCH_PURE_PYTHON"}
    if pure:
        env["HEVBENCH_PURE_PYTHON"] = "1"
    r = subprocess.run([sys.executable, "-m", "realtime_worker", "simulate", "--out", str(out),
                        "--no-compare", "--no-plots", "--quiet", *args],
                       cwd=ROOT, env=env, capture_output=True, text=True, timeout=600)
    assert r.returncode == 0, r.stderr
    summary = json.loads((out / "summary.json").read_text())
    assert summary["model_build"] == ("python" if pure else
                                      realtime_worker.model_build()), summary["model_build"]
    return summary, pq.read_table(out / "timeseries.parquet")


@pytest.mark.skipif(PURE, reason="compares the compiled build with the source")
@pytest.mark.parametrize("args", [
    ("--vehicle", "golf_gte_p2", "--cycle", "nedc@0:200"),
    ("--vehicle", "golf_gte_p2", "--cycle", "wltc_class3b@0:120", "--ice", "thermal"),
    ("--vehicle", "qashqai_epower_series", "--cycle", "nedc@0:200"),
], ids=["p2-map", "p2-thermal", "series"])
def test_compiled_and_source_agree_bit_for_bit(tmp_path: Path, args: tuple[str, ...]) -> None:
    s_c, t_c = _simulate(tmp_path / "compiled", False, *args)
    s_p, t_p = _simulate(tmp_path / "python", True, *args)
    assert {k: v for k, v in s_c.items() if k not in NOT_MODEL} == \
        {k: v for k, v in s_p.items() if k not in NOT_MODEL}
    # every channel of every sample, bit for bit (bytes: NaN equals NaN, -0.0 is not 0.0)
    assert t_c.column_names == t_p.column_names
    for name in t_c.column_names:
        a, b = t_c[name], t_p[name]
        if pa.types.is_floating(a.type):
            assert a.to_numpy().tobytes() == b.to_numpy().tobytes(), name
        else:
            assert a.to_pylist() == b.to_pylist(), name
