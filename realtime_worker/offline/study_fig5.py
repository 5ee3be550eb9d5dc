"""The paper's Fig. 5 for chosen points of a study: each chosen point's ICE operating points
on its own ICE's BSFC map (``fig5_points.png``, panels as in ``offline/plots.py``).

Which points (the study file's ``fig5``, or ``study --fig5``):

* a list of point numbers (the ``point`` column of the results);
* ``pareto`` (the default): with two or more objectives the non-dominated points of the first
  two on the chosen cycle, with one objective its best and its worst point; at most
  ``max_points``, spread evenly along the front (sorted by the first objective);
* ``none``: no Fig. 5.

The chosen points are run again on the chosen cycle (the study's first by default) in this
process, with their time series; their rows in the results do not change.
"""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from realtime_worker.io.study_files import Study

FIG5_FILE = "fig5_points.png"


def _spread(ordered: list[int], n: int) -> list[int]:
    """``n`` of ``ordered`` evenly spaced, the first and the last included."""
    if len(ordered) <= n:
        return ordered
    if n == 1:
        return ordered[:1]
    return [ordered[round(i * (len(ordered) - 1) / (n - 1))] for i in range(n)]


def chosen_points(study: Study, rows: list[dict[str, Any]]) -> list[int]:
    """The point numbers the study's ``fig5`` names, from its result rows."""
    from realtime_worker.offline.study_plots import pareto_front

    want = study.fig5.points
    if want == "none":
        return []
    if isinstance(want, list):
        return list(want)
    cycle = study.fig5.cycle or study.cycles[0]
    objs = study.objectives
    good = [r for r in rows if r.get("cycle") == cycle and r.get("error") is None
            and all(isinstance(r.get(o), (int, float)) for o in objs[:2])]
    if not good:
        return []
    if len(objs) >= 2:
        pts = [(float(r[objs[0]]), float(r[objs[1]])) for r in good]
        front = sorted(pareto_front(pts), key=lambda k: pts[k])
        ordered = [int(good[k]["point"]) for k in front]
    else:
        by = sorted(good, key=lambda r: float(r[objs[0]]))
        ordered = [int(by[0]["point"])] + ([int(by[-1]["point"])] if len(by) > 1 else [])
    return _spread(ordered, study.fig5.max_points)


def _label(index: int, point: dict[str, Any]) -> str:
    def fmt(v: Any) -> str:
        return f"{v:.4g}" if isinstance(v, float) else str(v)

    return f"point {index}: " + ", ".join(f"{k.removeprefix('params.')}={fmt(v)}"
                                         for k, v in point.items())


def with_choice(study: Study, override: list[int] | str | None, total: int) -> Study:
    """The study with ``override`` as its Fig. 5 choice (None: the file's), checked against
    its ``total`` points before anything runs."""
    from realtime_worker.io.study_files import Fig5, StudyError

    if override is not None:
        try:
            fig5 = Fig5.model_validate({**study.fig5.model_dump(), "points": override})
        except ValueError as exc:
            raise StudyError(f"study {study.name}: fig5 {override!r}: {exc}") from None
        study = study.model_copy(update={"fig5": fig5})
    want = study.fig5.points
    bad = [i for i in want if i >= total] if isinstance(want, list) else []
    if bad:
        raise StudyError(f"study {study.name}: fig5 names point(s) {bad}; the study has "
                         f"points 0..{total - 1}")
    return study


def write_fig5(study: Study, all_points: list[dict[str, Any]], rows: list[dict[str, Any]],
               out_dir: Path) -> list[str]:
    """Run the chosen points (``with_choice``) again with their series and draw them; the
    images written (``[FIG5_FILE]`` or none). A chosen point that does not run is left out
    and named in the figure's title."""
    from realtime_worker.io.study_files import study_cycle
    from realtime_worker.offline import plots
    from realtime_worker.offline.simulate import run_cycle
    from realtime_worker.offline.study import point_vehicle

    chosen = [i for i in chosen_points(study, rows) if i < len(all_points)]
    if not chosen:
        return []
    cycle_name = study.fig5.cycle or study.cycles[0]
    cycle = study_cycle(cycle_name)
    runs = []
    labels = []
    left_out = []
    for i in chosen:
        try:
            vp, params = point_vehicle(study, all_points[i])
            out = run_cycle(vp, cycle, study.dt_s, 100.0, params=params or None)
        except (ValueError, ArithmeticError, OSError) as exc:
            left_out.append(f"point {i} left out: {type(exc).__name__}: {exc}"[:160])
            continue
        runs.append((vp, out.summary, out.rows))
        labels.append(_label(i, all_points[i]))
    if not runs:
        return []
    title = f"study {study.name}: ICE operating points on {cycle_name}"
    plots.fig5_operating_points(out_dir / FIG5_FILE, runs,
                                title="\n".join([title, *left_out]), labels=labels)
    return [FIG5_FILE]
