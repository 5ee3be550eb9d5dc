"""Design studies: many offline runs of one study file, on Dask distributed.

A study file (YAML, validated by realtime_worker/io/study_files.py: unknown keys and bad
values are refused with their place) names a base vehicle, the cycles every point drives,
the factors and the design:

```yaml
name: p2_doh
vehicle: golf_gte_p2
cycles: [nedc, wltc_class3b]
dt_s: 0.001
design: {kind: full_factorial}          # or {kind: latin_hypercube, samples: 20, seed: 1},
                                        # or {kind: nsga2, trials: 40, population: 10}
factors:
  - {path: hybridisation.doh, values: [0.1, 0.2, 0.3, 0.4, 0.5]}
  - {path: body.mass_kg, range: [1550, 1700]}          # latin hypercube: a range
  - {path: vehicle, values: [golf_gte_p2, prius3_power_split]}   # the vehicle itself
  - {path: params.soc_target, values: [0.5, 0.55]}     # a live parameter (RunSpec params)
```

A factor's ``path`` is a key of the vehicle file (dotted: ``strategy.soc_target``,
``hybridisation.doh``; a missing section is created), ``vehicle`` (another vehicle file by
name) or ``params.<name>`` (a live parameter the run starts with). Every point runs every
cycle (``run_point``, a plain function of plain data: it runs in any Dask worker process).
A point that fails (a value its vehicle refuses) becomes a row with its error; the others
run on. Rows are appended to ``results.csv`` as they arrive and each finished point is kept
under ``points/<key>.json``, the key a hash of what its rows depend on (``point_key``): the
same study run again resumes, running only the points it lacks (and those that failed).
``progress.json`` says how far it is after every point (``Progress``). At the end
``results.parquet`` / ``results.json`` (factors, KPIs, wall time) and the pictures of
offline/study_plots.py (factor effects, Pareto front, ``index.html``).

Dask: a LocalCluster on 127.0.0.1 (``workers`` processes, one thread each, no dashboard,
TLS links with a certificate made for it alone) by default; ``--scheduler tls://host:8786``
uses a cluster started with ``dask scheduler`` / ``dask worker`` and TLS client certificates
(docs/studies.md). A plain ``tcp://`` scheduler is refused: it runs whatever anyone who
reaches it sends.
"""

from __future__ import annotations

import copy
import csv
import hashlib
import itertools
import json
import math
import os
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

from realtime_worker.io import yaml_unique
from realtime_worker.io.study_files import (
    PROGRESS_FILE,
    Fig5,
    Study,
    StudyError,
    load_study,
    planned_points,
)
from realtime_worker.io.study_files import study_cycle as _cycle
from realtime_worker.io.vehicle_files import parse_vehicle, to_params, vehicle_path
from realtime_worker.model.params import VehicleParams

__all__ = ["Fig5", "Study", "StudyError", "load_study", "points", "run_study", "run_point",
           "point_key", "local_cluster", "scheduler_security", "iter_errors", "Optimiser"]

# the summary figures every row carries (besides the study's own objectives)
ROW_KPIS = ("fuel_l_per_100km", "fuel_l_per_100km_soc_corrected", "co2_g_per_km", "soc_start",
            "soc_end", "electric_energy_kwh", "ice_starts", "trace_violation_share",
            "energy_balance_residual_share", "degree_of_hybridisation",
            "ice_bsfc_time_mean_g_kwh", "wall_time_s", "realtime_factor", "model_build")


def points(study: Study) -> list[dict[str, Any]]:
    """The design's factor settings, each {path: value}, in a fixed order (an optimiser's
    come generation by generation: ``Optimiser``)."""
    fs = study.factors
    if study.design.kind == "nsga2":
        raise StudyError(f"study {study.name}: an nsga2 design has no fixed points")
    if study.design.kind == "full_factorial":
        levels = [f.values or [] for f in fs]
        return [dict(zip((f.path for f in fs), combo, strict=True))
                for combo in itertools.product(*levels)]
    from scipy.stats import qmc

    n = study.design.samples or 1
    unit = qmc.LatinHypercube(d=len(fs), seed=study.design.seed).random(n)
    out = []
    for row in unit:
        p: dict[str, Any] = {}
        for f, u in zip(fs, row, strict=True):
            if f.range is not None:
                p[f.path] = f.range[0] + float(u) * (f.range[1] - f.range[0])
            else:
                vals = f.values or []
                p[f.path] = vals[min(int(u * len(vals)), len(vals) - 1)]
        out.append(p)
    return out


class Optimiser:
    """The nsga2 design: optuna's NSGA-II sampler (multi-objective, all minimised: each
    objective's mean over the study's cycles), asked a generation of ``population`` points at
    a time until ``trials``; a point that failed is told as failed."""

    def __init__(self, study: Study) -> None:
        import optuna

        optuna.logging.set_verbosity(optuna.logging.WARNING)
        d = study.design
        self.study = study
        self.left = d.trials or 0
        self.population = d.population
        self.opt = optuna.create_study(
            directions=["minimize"] * len(study.objectives),
            sampler=optuna.samplers.NSGAIISampler(population_size=d.population, seed=d.seed))
        self.dists: dict[str, Any] = {}
        for f in study.factors:
            if f.range is not None:
                self.dists[f.path] = optuna.distributions.FloatDistribution(*f.range)
            else:
                self.dists[f.path] = optuna.distributions.CategoricalDistribution(
                    list(f.values or []))
        self.asked: list[Any] = []

    def ask(self) -> list[dict[str, Any]]:
        """The next generation's points ([] when the trials are used up)."""
        n = min(self.population, self.left)
        self.left -= n
        self.asked = [self.opt.ask(self.dists) for _ in range(n)]
        return [dict(t.params) for t in self.asked]

    def tell(self, rows_by_point: list[list[dict[str, Any]]]) -> None:
        """The asked generation's rows, in the order asked."""
        import optuna

        for trial, rows in zip(self.asked, rows_by_point, strict=True):
            vals = []
            for k in self.study.objectives:
                xs = [r.get(k) for r in rows if not r.get("error")]
                ok = len(xs) == len(rows) and all(isinstance(x, int | float) and
                                                  math.isfinite(x) for x in xs)
                if not ok:
                    break
                vals.append(sum(float(x) for x in xs if x is not None) / len(xs))
            if len(vals) == len(self.study.objectives):
                self.opt.tell(trial, vals)
            else:
                self.opt.tell(trial, state=optuna.trial.TrialState.FAIL)


def _set(data: dict[str, Any], dotted: str, value: Any) -> None:
    keys = dotted.split(".")
    node = data
    for k in keys[:-1]:
        nxt = node.get(k)
        if nxt is None:
            nxt = node[k] = {}
        if not isinstance(nxt, dict):
            raise ValueError(f"{dotted}: {k} is not a section of the vehicle file")
        node = nxt
    node[keys[-1]] = value


def _point_inputs(study: Study, point: dict[str, Any]) -> tuple[str, dict[str, Any],
                                                                  dict[str, Any]]:
    """(vehicle name, its file's data with the point's keys set, live parameters)."""
    name = str(point.get("vehicle", study.vehicle))
    path = vehicle_path(name)
    data = copy.deepcopy(yaml_unique.safe_load(path.read_text(encoding="utf-8")))
    params = {}
    for key, value in point.items():
        if key == "vehicle":
            continue
        if key.startswith("params."):
            params[key.removeprefix("params.")] = value
        else:
            _set(data, key, value)
    return name, data, params


def point_vehicle(study: Study, point: dict[str, Any]) -> tuple[VehicleParams, dict[str, Any]]:
    """A point's vehicle model and the live parameters it starts with (ValueError/OSError:
    a value its vehicle refuses)."""
    name, data, params = _point_inputs(study, point)
    return to_params(parse_vehicle(data, f"{name} with {point}"), f"{name} with {point}"), params


def point_key(study: Study, point: dict[str, Any]) -> str:
    """What a point's rows depend on, hashed: the vehicle file's data with the point's values,
    the live parameters, the cycles, dt and the objectives (a changed vehicle file or study is
    another key; the maps and the code are not in it)."""
    try:
        name, data, params = _point_inputs(study, point)
        what: Any = {"vehicle": name, "data": data, "params": params}
    except (ValueError, OSError) as exc:
        what = {"point": point, "error": str(exc)}
    blob = json.dumps({"inputs": what, "cycles": study.cycles, "dt_s": study.dt_s,
                       "objectives": study.objectives}, sort_keys=True, default=str)
    return hashlib.sha256(blob.encode()).hexdigest()


def run_point(study_json: str, index: int, point: dict[str, Any]) -> list[dict[str, Any]]:
    """One design point on every cycle of the study: one row each (KPIs, or ``error``).
    Plain data in and out, so that it runs in any Dask worker."""
    from realtime_worker.offline.simulate import run_cycle

    study = Study.model_validate_json(study_json)
    base = {f"factor.{k}": v for k, v in point.items()}
    try:
        vp, params = point_vehicle(study, point)
    except (ValueError, OSError) as exc:
        return [{"point": index, "cycle": c, **base, "error": str(exc)} for c in study.cycles]
    rows = []
    for c in study.cycles:
        row: dict[str, Any] = {"point": index, "cycle": c, **base, "vehicle": vp.name}
        try:
            s = run_cycle(vp, _cycle(c), study.dt_s, 1.0, params=params or None).summary
            for k in (*ROW_KPIS, *study.objectives):
                row[k] = s.get(k)
            row["error"] = None
        except (ValueError, ArithmeticError) as exc:
            row["error"] = f"{type(exc).__name__}: {exc}"
        rows.append(row)
    return rows


def local_cluster(workers: int) -> Any:
    """A LocalCluster on 127.0.0.1 whose links are TLS with a certificate made for it alone
    (``Security.temporary``): a process on this machine without it cannot connect, submit
    work or read results. One thread per worker process, no dashboard."""
    from dask.distributed import LocalCluster, Security

    return LocalCluster(n_workers=workers, threads_per_worker=1, processes=True,
                        host="127.0.0.1", protocol="tls://", security=Security.temporary(),
                        dashboard_address=None)


def scheduler_security(scheduler: str, ca_file: str | None = None, cert: str | None = None,
                       key: str | None = None) -> Any:
    """The client's credentials for a running scheduler: TLS only (a ``tcp://`` scheduler runs
    whatever anyone who reaches it sends). The files given, else Dask's own configuration
    (``distributed.comm.tls``)."""
    from dask.distributed import Security

    if not scheduler.startswith("tls://"):
        raise StudyError(f"scheduler {scheduler!r}: only tls:// schedulers (a plain tcp:// "
                         "one has no authentication); start it with --tls-ca-file, "
                         "--tls-cert and --tls-key (docs/studies.md)")
    given = {"tls_ca_file": ca_file, "tls_client_cert": cert, "tls_client_key": key}
    if any(given.values()) and not all(given.values()):
        raise StudyError("--tls-ca-file, --tls-cert and --tls-key go together")
    if all(given.values()):
        for flag, f in zip(("--tls-ca-file", "--tls-cert", "--tls-key"), given.values(),
                           strict=True):
            if not Path(str(f)).is_file():
                raise StudyError(f"{flag} {f}: no such file")
        return Security(require_encryption=True, **given)
    sec = Security(require_encryption=True)
    if not (sec.tls_ca_file and sec.tls_client_cert):
        raise StudyError(f"scheduler {scheduler}: no client certificate (give --tls-ca-file, "
                         "--tls-cert, --tls-key or set distributed.comm.tls in the Dask "
                         "configuration)")
    return sec


def run_study(study: Study, out_dir: Path, scheduler: str | None = None, workers: int = 2,
              progress: bool = True, security: Any = None,
              fig5: list[int] | str | None = None) -> list[dict[str, Any]]:
    """Every point on Dask (a TLS LocalCluster unless ``scheduler``, whose ``security`` is
    ``scheduler_security``'s); rows as they complete. An nsga2 design runs generation by
    generation, each one asked of the optimiser with the rows of the one before. ``fig5``:
    the points of Fig. 5 instead of the study file's choice (study_fig5.py)."""
    from dask.distributed import Client

    if scheduler is not None and security is None:
        security = scheduler_security(scheduler)
    out_dir.mkdir(parents=True, exist_ok=True)
    cache = out_dir / "points"  # finished points by key: a study run again resumes
    cache.mkdir(exist_ok=True)
    spec = study.model_dump_json()
    optimiser = Optimiser(study) if study.design.kind == "nsga2" else None
    first = points(study) if optimiser is None else optimiser.ask()
    total = planned_points(study)
    from realtime_worker.offline import study_fig5

    study = study_fig5.with_choice(study, fig5, total)
    (out_dir / "study.json").write_text(json.dumps({"study": study.model_dump(),
                                                    "points": first}, indent=2) + "\n")
    cluster = None
    if scheduler is None:
        cluster = local_cluster(workers)
        client = Client(cluster)
    else:
        client = Client(scheduler, security=security)
    rows: list[dict[str, Any]] = []
    all_points: list[dict[str, Any]] = []
    resumed = 0
    bar = Progress(out_dir, total, study.name if progress else None)
    t0 = time.perf_counter()
    try:
        with (out_dir / "results.csv").open("w", newline="") as fh:
            writer = csv.DictWriter(fh, fieldnames=_columns(study), extrasaction="ignore")
            writer.writeheader()
            batch = first
            while batch:
                got, n_cached = _run_batch(client, spec, study, batch, len(all_points), cache,
                                           writer, fh, bar)
                all_points.extend(batch)
                resumed += n_cached
                for new in got:
                    rows.extend(new)
                if optimiser is None:
                    break
                optimiser.tell(got)
                batch = optimiser.ask()
    except BaseException:
        bar.close("failed")
        raise
    finally:
        client.close()
        if cluster is not None:
            cluster.close()
    (out_dir / "study.json").write_text(json.dumps({"study": study.model_dump(),
                                                    "points": all_points}, indent=2) + "\n")
    rows.sort(key=lambda r: (r["point"], study.cycles.index(r["cycle"])))
    wall = time.perf_counter() - t0
    (out_dir / "results.json").write_text(json.dumps(
        {"rows": rows, "wall_time_s": wall, "points": len(all_points), "resumed": resumed},
        indent=2, default=_num) + "\n")
    import pandas as pd

    frame = pd.DataFrame(rows, columns=_columns(study))
    for col in frame.columns:  # a factor of numbers and names: text (parquet wants one type)
        if frame[col].dtype == object and frame[col].map(type).nunique() > 1:
            frame[col] = frame[col].map(lambda v: None if v is None else str(v))
    frame.to_parquet(out_dir / "results.parquet", index=False)
    from realtime_worker.offline import study_plots

    images = study_fig5.write_fig5(study, all_points, rows, out_dir)
    study_plots.write_all(study, rows, _columns(study), out_dir, images)
    bar.close("done")
    return rows


def _run_batch(client: Any, spec: str, study: Study, batch: list[dict[str, Any]], start: int,
               cache: Path, writer: Any, fh: Any, bar: Progress
               ) -> tuple[list[list[dict[str, Any]]], int]:
    """Run ``batch`` (points numbered from ``start``) on the cluster, the cached ones from
    ``cache``; every point's rows written as they come; returns them in the batch's order and
    how many came from the cache."""
    from dask.distributed import as_completed

    keys = [point_key(study, p) for p in batch]
    out: list[list[dict[str, Any]] | None] = [None] * len(batch)
    for j, k in enumerate(keys):
        f = cache / f"{k}.json"
        if f.is_file():
            cached = json.loads(f.read_text())
            if not any(r.get("error") for r in cached):  # failed points run again
                out[j] = [{**r, "point": start + j} for r in cached]
    n_cached = sum(o is not None for o in out)
    for o in out:
        if o is not None:
            writer.writerows(o)
    bar.update([o for o in out if o is not None], cached=True)
    futures = {client.submit(run_point, spec, start + j, p, pure=False): j
               for j, p in enumerate(batch) if out[j] is None}
    for fut in as_completed(list(futures)):
        new = fut.result()
        j = futures[fut]
        out[j] = new
        writer.writerows(new)
        fh.flush()
        (cache / f"{keys[j]}.json").write_text(json.dumps(new, default=_num))
        bar.update([new])
    return [o if o is not None else [] for o in out], n_cached


class Progress:
    """How far the study is, for the people watching: a tqdm bar on stderr (``name`` given)
    and ``progress.json`` in the output folder, rewritten atomically (a reader never sees half
    a file) after every point: ``{"state": "running" | "done" | "failed", "total", "done",
    "failed", "cached", "updated_at"}``. ``done`` counts the finished points, those that
    failed (a row with an error) and those read from the cache among them."""

    def __init__(self, out_dir: Path, total: int, name: str | None) -> None:
        self.path = out_dir / PROGRESS_FILE
        self.counts = {"total": total, "done": 0, "failed": 0, "cached": 0}
        self.bar = None
        if name is not None:
            import sys

            from tqdm import tqdm

            self.bar = tqdm(total=total, unit="point", desc=name, file=sys.stderr)
        self._write("running")

    def update(self, finished: list[list[dict[str, Any]]], cached: bool = False) -> None:
        if not finished:
            return
        self.counts["done"] += len(finished)
        self.counts["failed"] += sum(any(r.get("error") for r in rows) for rows in finished)
        if cached:
            self.counts["cached"] += len(finished)
        if self.bar is not None:
            self.bar.update(len(finished))
        self._write("running")

    def close(self, state: str) -> None:
        if self.bar is not None:
            self.bar.close()
            self.bar = None
        self._write(state)

    def _write(self, state: str) -> None:
        tmp = self.path.with_suffix(".json.part")
        tmp.write_text(json.dumps({"state": state, **self.counts, "updated_at": time.time()}))
        os.replace(tmp, self.path)


def _columns(study: Study) -> list[str]:
    cols = ["point", "cycle", *(f"factor.{f.path}" for f in study.factors), "vehicle"]
    cols += [k for k in dict.fromkeys((*ROW_KPIS, *study.objectives)) if k not in cols]
    return cols + ["error"]


def _num(v: Any) -> Any:
    return None if isinstance(v, float) and not math.isfinite(v) else str(v)


def iter_errors(rows: list[dict[str, Any]]) -> Iterator[str]:
    for r in rows:
        if r.get("error"):
            yield f"point {r['point']} on {r['cycle']}: {r['error']}"
