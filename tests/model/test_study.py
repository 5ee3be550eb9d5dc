"""Design studies (``python -m realtime_worker study``) on a real Dask LocalCluster: a full
factorial and a latin hypercube on cycle slices, a point its vehicle refuses recorded with the
reason while the others run, rows on disk as they arrive, and bad study files refused with
their place."""

from __future__ import annotations

import csv
import json
import subprocess
import sys
from pathlib import Path

import pytest

from realtime_worker.offline.study import (
    Study,
    StudyError,
    load_study,
    local_cluster,
    points,
    run_study,
    scheduler_security,
)

ROOT = Path(__file__).resolve().parents[2]


def _write(tmp: Path, text: str) -> Path:
    p = tmp / "study.yaml"
    p.write_text(text)
    return p


def test_full_factorial_on_a_local_cluster_records_a_refused_point(tmp_path: Path) -> None:
    """DoH 0.2 / 0.4 and one value the vehicle file refuses (DoH must be below 1) x two
    slices: 6 rows; the refused point's rows name the field, the others carry KPIs; the
    results CSV holds every row."""
    study = load_study(_write(tmp_path, """
name: t_doh
vehicle: golf_gte_p2
cycles: [nedc@0:60, wltc_class3b@0:60]
factors:
  - {path: hybridisation.doh, values: [0.2, 0.4, 1.5]}
objectives: [fuel_l_per_100km_soc_corrected, electric_energy_kwh]
"""))
    out = tmp_path / "out"
    rows = run_study(study, out, workers=2, progress=False)
    assert len(rows) == 6
    bad = [r for r in rows if r["error"]]
    assert {r["factor.hybridisation.doh"] for r in bad} == {1.5}
    assert all("hybridisation.doh" in r["error"] for r in bad), bad
    good = [r for r in rows if not r["error"]]
    assert len(good) == 4
    for r in good:
        assert r["trace_violation_share"] == 0.0
        assert abs(r["energy_balance_residual_share"]) < 1e-6
        assert r["degree_of_hybridisation"] == pytest.approx(r["factor.hybridisation.doh"],
                                                             abs=0.01)
    with (out / "results.csv").open() as fh:
        assert len(list(csv.DictReader(fh))) == 6
    assert json.loads((out / "results.json").read_text())["points"] == 3
    progress = json.loads((out / "progress.json").read_text())
    assert {k: progress[k] for k in ("state", "total", "done", "failed", "cached")} == {
        "state": "done", "total": 3, "done": 3, "failed": 1, "cached": 0}
    assert (out / "study.png").stat().st_size > 5000
    assert (out / "pareto.png").stat().st_size > 5000  # two objectives
    page = (out / "index.html").read_text()
    assert page.count("<tr>") == 7 and "study.png" in page and "pareto.png" in page
    # Fig. 5 of the Pareto points (the default choice): the refused point is not one of them
    assert (out / "fig5_points.png").stat().st_size > 5000 and "fig5_points.png" in page
    import pandas as pd

    table = pd.read_parquet(out / "results.parquet")
    assert len(table) == 6 and "factor.hybridisation.doh" in table.columns
    # run again: the two finished points come from the cache (same rows), the refused one
    # runs again (and is refused again)
    again = run_study(study, out, workers=1, progress=False)
    assert json.loads((out / "results.json").read_text())["resumed"] == 2
    progress = json.loads((out / "progress.json").read_text())
    assert (progress["done"], progress["failed"], progress["cached"]) == (3, 1, 2)
    def key(r: dict[str, object]) -> tuple[object, ...]:
        return (r["point"], r["cycle"], r.get("fuel_l_per_100km"), r["error"] is None)

    assert [key(r) for r in again] == [key(r) for r in rows]


def test_point_keys_follow_what_the_rows_depend_on() -> None:
    from realtime_worker.offline.study import point_key

    st = Study.model_validate({"name": "k", "cycles": ["nedc"],
                               "factors": [{"path": "body.mass_kg", "values": [1500.0]}]})
    a = point_key(st, {"body.mass_kg": 1500.0})
    assert a == point_key(st, {"body.mass_kg": 1500.0})
    assert a != point_key(st, {"body.mass_kg": 1501.0})
    other = Study.model_validate({**st.model_dump(), "dt_s": 0.002})
    assert a != point_key(other, {"body.mass_kg": 1500.0})


def test_latin_hypercube_covers_each_range_once_per_stratum() -> None:
    """n samples: each factor's range split in n equal strata has one sample in each (the
    defining property of a latin hypercube); categorical factors take each level."""
    study = Study.model_validate({
        "name": "lhs", "cycles": ["nedc"], "design": {"kind": "latin_hypercube",
                                                      "samples": 10, "seed": 3},
        "factors": [{"path": "body.mass_kg", "range": [1000.0, 2000.0]},
                    {"path": "vehicle", "values": ["golf_gte_p2", "prius3_power_split"]}]})
    pts = points(study)
    assert len(pts) == 10
    strata = sorted(int((p["body.mass_kg"] - 1000.0) / 100.0) for p in pts)
    assert strata == list(range(10))
    assert {p["vehicle"] for p in pts} == {"golf_gte_p2", "prius3_power_split"}
    assert points(study) == pts  # the seed makes it repeatable


@pytest.mark.parametrize(("text", "message"), [
    ("name: x\ncycles: [nedc]\nfactors: []\n", "factors"),
    ("name: x\ncycles: [nedc]\nfactors:\n  - {path: body.mass_kg, range: [1500, 1400]}\n"
     "design: {kind: latin_hypercube, samples: 4}\n", "range low must be below high"),
    ("name: x\ncycles: [nedc]\nfactors:\n  - {path: body.mass_kg, range: [1400, 1500]}\n",
     "full_factorial needs levels"),
    ("name: x\ncycles: [atlantis]\nfactors:\n  - {path: body.mass_kg, values: [1400]}\n",
     "atlantis"),
    ("name: x\nvehicle: batmobile\ncycles: [nedc]\nfactors:\n  - {path: body.mass_kg, "
     "values: [1400]}\n", "unknown vehicle 'batmobile'"),
    ("name: x\ncycles: [nedc]\nfactorz: 1\n", "factorz"),
    ("name: x\ncycles: [nedc\n", "not valid YAML"),
    ("name: x\ncycles: [nedc]\nfactors:\n  - {path: body.mass_kg, values: [1400]}\n"
     "fig5: {cycle: wltc_class3b}\n", "fig5.cycle 'wltc_class3b' is not one of"),
    ("name: x\ncycles: [nedc]\nfactors:\n  - {path: body.mass_kg, values: [1400]}\n"
     "fig5: {points: [-1]}\n", "fig5.points"),
])
def test_bad_study_files_are_refused_with_the_place(tmp_path: Path, text: str,
                                                    message: str) -> None:
    with pytest.raises(StudyError) as err:
        load_study(_write(tmp_path, text))
    assert message in str(err.value) and "study.yaml" in str(err.value)


def test_study_cli_refuses_a_bad_file_without_a_traceback(tmp_path: Path) -> None:
    p = _write(tmp_path, "name: x\ncycles: [nedc]\nfactors: 3\n")
    r = subprocess.run([sys.executable, "-m", "realtime_worker", "study", str(p), "--quiet"],
                       cwd=ROOT, capture_output=True, text=True, timeout=120)
    assert r.returncode == 2 and "factors" in r.stderr and "Traceback" not in r.stderr


def test_the_same_study_on_a_dask_scheduler_and_worker_of_their_own(tmp_path: Path) -> None:
    """``--scheduler``: a ``dask scheduler`` and a ``dask worker`` started as processes (on
    loopback, TLS with client certificates, no dashboards), the study's rows come back from
    that worker; a client without the CA's certificate is refused."""
    from dask.distributed import Client, Security

    from tests.helpers import dask_tls_cluster

    with dask_tls_cluster(tmp_path, ROOT) as (addr, pem):
        sec = scheduler_security(addr, pem["ca"], pem["cert"], pem["key"])
        # strangers: no TLS at all, and TLS with a certificate of another CA
        with pytest.raises(OSError):
            Client(addr.replace("tls://", "tcp://"), timeout=3)
        with pytest.raises(OSError):
            Client(addr, timeout=3, security=Security.temporary())
        study = Study.model_validate({
            "name": "remote", "vehicle": "golf_gte_p2", "cycles": ["nedc@0:40"],
            "factors": [{"path": "body.mass_kg", "values": [1550.0, 1700.0]}]})
        rows = run_study(study, tmp_path / "out", scheduler=addr, progress=False,
                         security=sec)
        assert [r["error"] for r in rows] == [None, None]
        assert [r["factor.body.mass_kg"] for r in rows] == [1550.0, 1700.0]
        assert all(r["trace_violation_share"] == 0.0 for r in rows), rows


def test_the_local_cluster_takes_no_stranger(tmp_path: Path) -> None:
    """The default LocalCluster's links are TLS with its own certificate: a plain client, or
    one with another certificate, cannot connect; the study's own client can."""
    from dask.distributed import Client, Security

    with local_cluster(1) as cluster:
        addr = cluster.scheduler_address
        assert addr.startswith("tls://127.0.0.1:")
        with pytest.raises(OSError):
            Client(addr.replace("tls://", "tcp://"), timeout=3)
        with pytest.raises(OSError):
            Client(addr, timeout=3, security=Security.temporary())
        with Client(cluster) as c:
            assert c.submit(sum, [1, 2], pure=False).result() == 3


@pytest.mark.parametrize(("scheduler", "files", "message"), [
    ("tcp://127.0.0.1:8786", (None, None, None), "only tls://"),
    ("tls://127.0.0.1:8786", ("ca.pem", None, None), "go together"),
    ("tls://127.0.0.1:8786", ("ca.pem", "c.pem", "k.pem"), "no such file"),
])
def test_scheduler_links_must_be_tls_with_certificates(
        tmp_path: Path, scheduler: str, files: tuple[str | None, ...], message: str) -> None:
    with pytest.raises(StudyError, match=message):
        scheduler_security(scheduler, *(str(tmp_path / f) if f else None for f in files))
    p = _write(tmp_path, "name: x\nvehicle: golf_gte_p2\ncycles: [nedc@0:20]\nfactors:\n"
               "  - {path: body.mass_kg, values: [1500.0]}\n")
    r = subprocess.run([sys.executable, "-m", "realtime_worker", "study", str(p), "--quiet",
                        "--scheduler", "tcp://127.0.0.1:9", "--out", str(tmp_path / "o")],
                       cwd=ROOT, capture_output=True, text=True, timeout=120)
    assert r.returncode == 2 and "only tls://" in r.stderr and "Traceback" not in r.stderr


def test_pareto_front_by_hand() -> None:
    """Minimising both: (1, 5), (2, 3), (4, 1) are not dominated; (3, 4) is (by (2, 3)), and
    (2, 5) is (by (1, 5) and (2, 3))."""
    from realtime_worker.offline.study_plots import pareto_front

    pts = [(1.0, 5.0), (3.0, 4.0), (2.0, 3.0), (4.0, 1.0), (2.0, 5.0)]
    assert pareto_front(pts) == [0, 2, 3]


def test_nsga2_optimises_generation_by_generation_and_resumes(tmp_path: Path) -> None:
    """An nsga2 design on a LocalCluster: 3 generations of 4 points, each asked with the rows
    of the one before; the same study again reads every point from the cache (optuna's
    sampler is seeded)."""
    study = Study.model_validate({
        "name": "opt", "vehicle": "golf_gte_p2", "cycles": ["nedc@0:30"],
        "design": {"kind": "nsga2", "trials": 12, "population": 4, "seed": 3},
        "factors": [{"path": "hybridisation.doh", "range": [0.1, 0.5]},
                    {"path": "body.mass_kg", "values": [1550.0, 1650.0]}],
        "objectives": ["fuel_l_per_100km_soc_corrected", "degree_of_hybridisation"]})
    with pytest.raises(StudyError, match="no fixed points"):
        points(study)
    rows = run_study(study, tmp_path / "out", workers=1, progress=False)
    assert sorted({r["point"] for r in rows}) == list(range(12))
    assert all(r["error"] is None for r in rows), [r["error"] for r in rows]
    does = [r["factor.hybridisation.doh"] for r in rows]
    assert all(0.1 <= d <= 0.5 for d in does) and len(set(does)) == 12
    # the DoH the vehicle reports is the factor's value (the objective is the design's)
    for r in rows:
        assert r["degree_of_hybridisation"] == pytest.approx(r["factor.hybridisation.doh"],
                                                             rel=1e-6)
    saved = json.loads((tmp_path / "out" / "results.json").read_text())
    assert saved["points"] == 12 and saved["resumed"] == 0
    again = run_study(study, tmp_path / "out", workers=1, progress=False)
    assert json.loads((tmp_path / "out" / "results.json").read_text())["resumed"] == 12
    assert [r["factor.hybridisation.doh"] for r in again] == does


def test_nsga2_needs_its_trials() -> None:
    with pytest.raises(ValueError, match="nsga2 needs trials"):
        Study.model_validate({"name": "x", "cycles": ["nedc"], "design": {"kind": "nsga2"},
                              "factors": [{"path": "body.mass_kg", "range": [1500, 1600]}]})
