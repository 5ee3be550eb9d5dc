"""Study files (``studies/*.yaml``): the design study's schema, validated at the edge.

A study file names a base vehicle, the cycles every point drives, the factors and the design
(``realtime_worker/offline/study.py`` runs it; docs/studies.md describes the format). Unknown
keys and bad values are refused with their place (``factors.0.range: ...``), an unknown
vehicle or cycle with its name, before anything runs. The backend reads study files through
this module too (its Studies page offers and validates them).
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Annotated, Literal

import yaml
from pydantic import BaseModel, ConfigDict, Field, ValidationError, model_validator

from realtime_worker.contract.runspec import parse_spec
from realtime_worker.io import yaml_unique
from realtime_worker.io.cycle_files import resolve_cycle
from realtime_worker.io.vehicle_files import vehicle_path
from realtime_worker.model.cycles import Cycle

# the progress file a running study keeps in its output folder (``write_progress``)
PROGRESS_FILE = "progress.json"


class StudyError(ValueError):
    """A study file that cannot run: names the file and the problem."""


class _Strict(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)


class Factor(_Strict):
    path: Annotated[str, Field(pattern=r"^(vehicle|params\.[a-z0-9_]+|[a-z0-9_]+(\.[a-z0-9_]+)*)$")]
    values: list[float | str] | None = None  # levels (full factorial; sampled by LHS)
    range: tuple[float, float] | None = None  # latin hypercube: continuous [low, high]

    @model_validator(mode="after")
    def _one_of(self) -> Factor:
        if (self.values is None) == (self.range is None):
            raise ValueError(f"factor {self.path}: give values or range, one of them")
        if self.values is not None and not self.values:
            raise ValueError(f"factor {self.path}: values is empty")
        if self.range is not None and not self.range[0] < self.range[1]:
            raise ValueError(f"factor {self.path}: range low must be below high")
        return self


class Design(_Strict):
    kind: Literal["full_factorial", "latin_hypercube", "nsga2"] = "full_factorial"
    samples: Annotated[int, Field(ge=1, le=100_000)] | None = None  # latin hypercube
    trials: Annotated[int, Field(ge=2, le=100_000)] | None = None  # nsga2: points in all
    population: Annotated[int, Field(ge=2, le=10_000)] = 10  # nsga2: points per generation
    seed: int = 0

    @model_validator(mode="after")
    def _samples(self) -> Design:
        if self.kind == "latin_hypercube" and self.samples is None:
            raise ValueError("design latin_hypercube needs samples")
        if self.kind == "nsga2" and self.trials is None:
            raise ValueError("design nsga2 needs trials")
        return self


class Fig5(_Strict):
    """Which points get the paper's Fig. 5 (offline/study_fig5.py)."""

    points: Literal["pareto", "none"] | list[Annotated[int, Field(ge=0)]] = "pareto"
    cycle: str | None = None  # one of the study's cycles (default: its first)
    max_points: Annotated[int, Field(ge=1, le=12)] = 4


class Study(_Strict):
    name: Annotated[str, Field(pattern=r"^[A-Za-z0-9_-]{1,64}$")]
    description: str = ""
    vehicle: str = "golf_gte_p2"
    cycles: Annotated[list[str], Field(min_length=1)]
    dt_s: Annotated[float, Field(gt=0.0, le=0.1)] = 0.001
    design: Design = Design()
    factors: Annotated[list[Factor], Field(min_length=1)]
    objectives: list[str] = ["fuel_l_per_100km_soc_corrected"]
    fig5: Fig5 = Fig5()

    @model_validator(mode="after")
    def _design_fits(self) -> Study:
        if self.fig5.cycle is not None and self.fig5.cycle not in self.cycles:
            raise ValueError(f"fig5.cycle {self.fig5.cycle!r} is not one of the study's cycles")
        if self.design.kind == "full_factorial":
            ranged = [f.path for f in self.factors if f.values is None]
            if ranged:
                raise ValueError(f"full_factorial needs levels (values) for: {', '.join(ranged)}")
        names = [f.path for f in self.factors]
        if len(set(names)) != len(names):
            raise ValueError("a factor path appears twice")
        return self


def planned_points(study: Study) -> int:
    """How many points the design runs: every combination of the levels (full factorial),
    ``samples`` (latin hypercube) or ``trials`` (nsga2)."""
    if study.design.kind == "full_factorial":
        return math.prod(len(f.values or []) for f in study.factors)
    if study.design.kind == "latin_hypercube":
        return study.design.samples or 0
    return study.design.trials or 0


def parse_study(text: str, where: str) -> Study:
    """A study file's text, checked (schema, vehicles, cycles); ``where`` (its path or name)
    starts every error message."""
    try:
        data = yaml_unique.safe_load(text)
    except yaml.YAMLError as exc:
        raise StudyError(f"{where}: not valid YAML: {exc}") from None
    if not isinstance(data, dict):
        raise StudyError(f"{where}: expected a mapping at the top level")
    try:
        study = Study.model_validate(data)
    except ValidationError as exc:
        lines = [f"  {'.'.join(str(x) for x in e['loc']) or '(top level)'}: {e['msg']}"
                 for e in exc.errors()]
        raise StudyError(f"{where}: invalid study file:\n" + "\n".join(lines)) from None
    for name in {study.vehicle} | {str(v) for f in study.factors if f.path == "vehicle"
                                   for v in (f.values or [])}:
        try:
            vehicle_path(name)
        except ValueError as exc:
            raise StudyError(f"{where}: {exc}") from None
    for c in study.cycles:
        try:
            study_cycle(c)
        except ValueError as exc:
            raise StudyError(f"{where}: cycle {c!r}: {exc}") from None
    return study


def load_study(path: Path) -> Study:
    try:
        text = path.read_text(encoding="utf-8")
    except OSError as exc:
        raise StudyError(f"{path}: cannot read the study file: {exc.strerror}") from None
    except UnicodeDecodeError as exc:
        raise StudyError(f"{path}: not UTF-8 text ({exc.reason} at byte {exc.start})") from None
    return parse_study(text, str(path))


def study_cycle(text: str) -> Cycle:
    """A library cycle by name, ``name@start:end`` a slice of it (as a RunSpec's cycle)."""
    spec = parse_spec({"cycle": text}, "study cycle")
    return resolve_cycle(spec.cycle_name, spec.cycle_slice, None)
