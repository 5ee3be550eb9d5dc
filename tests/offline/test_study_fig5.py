"""Fig. 5 for chosen study points (offline/study_fig5.py): which points the choice names, the
figure of a real study run on a Dask LocalCluster, and choices refused before anything runs."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path
from typing import Any

import pytest

from realtime_worker.offline.study import Study, StudyError, load_study, run_study
from realtime_worker.offline.study_fig5 import chosen_points

ROOT = Path(__file__).resolve().parents[2]


def _study(**fig5: Any) -> Study:
    return Study.model_validate({
        "name": "f", "cycles": ["nedc", "wltc_class3b"],
        "objectives": ["fuel_l_per_100km_soc_corrected", "electric_energy_kwh"],
        "factors": [{"path": "hybridisation.doh", "values": [0.1, 0.2, 0.3, 0.4, 0.5]}],
        "fig5": fig5})


def _rows() -> list[dict[str, Any]]:
    """Five points on NEDC (fuel, electric energy): 0 (5, 1), 1 (4, 2), 2 (4.5, 2.5:
    dominated by 1), 3 (3, 3), 4 (2, 4); point 1 on WLTC is better still, and point 4 failed
    on WLTC (an error row)."""
    nedc = [(5.0, 1.0), (4.0, 2.0), (4.5, 2.5), (3.0, 3.0), (2.0, 4.0)]
    rows = [{"point": i, "cycle": "nedc", "error": None,
             "fuel_l_per_100km_soc_corrected": f, "electric_energy_kwh": e}
            for i, (f, e) in enumerate(nedc)]
    rows.append({"point": 1, "cycle": "wltc_class3b", "error": None,
                 "fuel_l_per_100km_soc_corrected": 1.0, "electric_energy_kwh": 0.5})
    rows.append({"point": 4, "cycle": "wltc_class3b", "error": "ValueError: no"})
    return rows


def test_pareto_choice_by_hand() -> None:
    """NEDC front: 4 (2, 4), 3 (3, 3), 1 (4, 2), 0 (5, 1), sorted by fuel; 2 is dominated.
    At most 3 of 4: the first, the last and the one at round(1.5) = 2 -> 4, 1, 0. On WLTC
    only point 1 is a valid row."""
    assert chosen_points(_study(max_points=4), _rows()) == [4, 3, 1, 0]
    assert chosen_points(_study(max_points=3), _rows()) == [4, 1, 0]
    assert chosen_points(_study(cycle="wltc_class3b"), _rows()) == [1]
    assert chosen_points(_study(points=[2, 0]), _rows()) == [2, 0]
    assert chosen_points(_study(points="none"), _rows()) == []


def test_one_objective_takes_the_best_and_the_worst() -> None:
    one = Study.model_validate({**_study().model_dump(),
                                "objectives": ["fuel_l_per_100km_soc_corrected"]})
    assert chosen_points(one, _rows()) == [4, 0]


def test_fig5_of_named_points_of_a_real_study(tmp_path: Path) -> None:
    """Two DoH points on a 60 s slice, both drawn: the figure exists, the page shows it."""
    p = tmp_path / "s.yaml"
    p.write_text("name: fig5t\nvehicle: golf_gte_p2\ncycles: [nedc@0:60]\ndt_s: 0.002\n"
                 "factors:\n  - {path: hybridisation.doh, values: [0.2, 0.4]}\n"
                 "fig5: {points: [1, 0]}\n")
    out = tmp_path / "out"
    rows = run_study(load_study(p), out, workers=1, progress=False)
    assert [r["error"] for r in rows] == [None, None]
    assert (out / "fig5_points.png").stat().st_size > 5000
    assert "fig5_points.png" in (out / "index.html").read_text()


def test_a_point_the_study_lacks_is_refused_before_anything_runs(tmp_path: Path) -> None:
    p = tmp_path / "s.yaml"
    p.write_text("name: fig5bad\ncycles: [nedc@0:10]\n"
                 "factors:\n  - {path: hybridisation.doh, values: [0.2, 0.4]}\n")
    out = tmp_path / "out"
    with pytest.raises(StudyError, match=r"fig5 names point\(s\) \[2\]; the study has "
                                         r"points 0\.\.1"):
        run_study(load_study(p), out, workers=1, progress=False, fig5=[2])
    assert not (out / "results.csv").exists()
    r = subprocess.run([sys.executable, "-m", "realtime_worker", "study", str(p), "--quiet",
                        "--fig5", "best"], cwd=ROOT, capture_output=True, text=True, timeout=120)
    assert r.returncode == 2 and "point numbers (3,7), pareto or none" in r.stderr
    assert "Traceback" not in r.stderr
