"""A study's pictures (realtime_worker/offline/study.py): the factor effects (each objective
over each factor, one colour per cycle: ``study.png``), the Pareto front of the first two
objectives when there are two (both minimised: ``pareto.png``) and ``index.html``, one page
with the table and the pictures (with the Fig. 5 of chosen points, study_fig5.py) to open in a
browser."""

from __future__ import annotations

import html
from pathlib import Path
from typing import TYPE_CHECKING, Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

if TYPE_CHECKING:
    from realtime_worker.offline.study import Study


def _ok(rows: list[dict[str, Any]], obj: str) -> list[dict[str, Any]]:
    return [r for r in rows if r.get("error") is None and isinstance(r.get(obj), (int, float))]


def effects(study: Study, rows: list[dict[str, Any]], path: Path) -> None:
    objs, facs = study.objectives, study.factors
    fig, axes = plt.subplots(len(objs), len(facs), figsize=(5.0 * len(facs), 3.8 * len(objs)),
                             squeeze=False)
    for i, obj in enumerate(objs):
        good = _ok(rows, obj)
        for j, f in enumerate(facs):
            ax = axes[i][j]
            col = f"factor.{f.path}"
            levels = sorted({str(r[col]) for r in good}) if f.values and any(
                isinstance(v, str) for v in f.values) else None
            for c in study.cycles:
                pts = [(r[col], r[obj]) for r in good if r["cycle"] == c]
                if not pts:
                    continue
                xs = [levels.index(str(x)) if levels else x for x, _ in pts]
                style = "o-" if len(facs) == 1 and not levels else "o"  # no lines across names
                order = sorted(range(len(xs)), key=lambda k: xs[k])
                ax.plot([xs[k] for k in order], [pts[k][1] for k in order], style, label=c,
                        alpha=0.75)
            if levels:
                ax.set_xticks(range(len(levels)), levels, rotation=15, fontsize=8)
            ax.set_xlabel(f.path)
            ax.set_ylabel(obj)
            ax.grid(alpha=0.3)
            if ax.lines:
                ax.legend(fontsize=8)
            else:
                ax.text(0.5, 0.5, f"no {obj} in any run", ha="center", transform=ax.transAxes)
    fig.suptitle(f"study {study.name}: factor effects")
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)


def pareto_front(points: list[tuple[float, float]]) -> list[int]:
    """Indices of the non-dominated points, both coordinates minimised."""
    front = []
    for i, (a, b) in enumerate(points):
        if not any((x <= a and y <= b) and (x < a or y < b) for x, y in points):
            front.append(i)
    return front


def pareto(study: Study, rows: list[dict[str, Any]], path: Path) -> None:
    o1, o2 = study.objectives[:2]
    fig, ax = plt.subplots(figsize=(6.5, 5))
    for c in study.cycles:
        good = [r for r in _ok(_ok(rows, o1), o2) if r["cycle"] == c]
        pts = [(float(r[o1]), float(r[o2])) for r in good]
        if not pts:
            continue
        line = ax.scatter([p[0] for p in pts], [p[1] for p in pts], s=14, alpha=0.5, label=c)
        front = sorted(pts[k] for k in pareto_front(pts))
        ax.plot([p[0] for p in front], [p[1] for p in front], "-", color=line.get_facecolor()[0],
                lw=2, label=f"{c}: Pareto front")
    ax.set_xlabel(o1)
    ax.set_ylabel(o2)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    ax.set_title(f"study {study.name}:\n{o1} vs {o2}", fontsize=10)
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)


def page(study: Study, rows: list[dict[str, Any]], columns: list[str], path: Path,
         images: list[str]) -> None:
    def cell(v: Any) -> str:
        if isinstance(v, float):
            return f"{v:.4g}"
        return html.escape("" if v is None else str(v))

    head = "".join(f"<th>{html.escape(c)}</th>" for c in columns)
    body = "".join("<tr>" + "".join(f"<td>{cell(r.get(c))}</td>" for c in columns) + "</tr>"
                   for r in rows)
    imgs = "".join(f'<p><img src="{html.escape(i)}" alt="{html.escape(i)}"></p>' for i in images)
    path.write_text(
        "<!doctype html><meta charset=utf-8>"
        f"<title>study {html.escape(study.name)}</title>"
        "<style>body{font-family:sans-serif}table{border-collapse:collapse;font-size:12px}"
        "td,th{border:1px solid #ccc;padding:2px 6px}img{max-width:100%}</style>"
        f"<h1>study {html.escape(study.name)}</h1><p>{html.escape(study.description)}</p>"
        f"{imgs}<table><tr>{head}</tr>{body}</table>\n", encoding="utf-8")


def write_all(study: Study, rows: list[dict[str, Any]], columns: list[str],
              out_dir: Path, more_images: list[str] | None = None) -> None:
    effects(study, rows, out_dir / "study.png")
    images = ["study.png"]
    if len(study.objectives) >= 2:
        pareto(study, rows, out_dir / "pareto.png")
        images.append("pareto.png")
    images += more_images or []
    page(study, rows, columns, out_dir / "index.html", images)
