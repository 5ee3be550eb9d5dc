"""/api/studies: design studies (backend/studies.py, docs/studies.md).

Any logged-in role lists the study files and the studies, follows their progress, reads the
results table and the plots. Operators and admins upload a study file (checked: a refused
one is a 422 naming the problem and its place), launch, cancel, resume and delete studies;
each launch, cancel, resume and delete is in the audit trail (``GET /api/studies/audit``,
``name`` ``study.launch`` / ``study.cancel`` / ``study.resume`` / ``study.delete``,
``run_id`` the study's id).
"""

from __future__ import annotations

import json
import re
import shutil
from pathlib import Path
from typing import Annotated, Any

from fastapi import APIRouter, File, HTTPException, Query, UploadFile, status
from fastapi.responses import FileResponse

from backend.deps import Operator, Services, ServicesDep, Viewer
from backend.repos import Role, User
from backend.schemas import (
    AuditOut,
    Message,
    StudyFileOut,
    StudyLaunch,
    StudyOut,
    StudyProgress,
    StudyResults,
)
from backend.studies import (
    ACTIVE,
    MAX_STUDY_YAML_BYTES,
    SERVED_FILES,
    StudyConflict,
    StudyFile,
    StudyFiles,
)
from realtime_worker.io.study_files import Study, StudyError, parse_study

router = APIRouter(prefix="/api/studies", tags=["studies"])
_ID = re.compile(r"^[A-Za-z0-9_-]{1,100}$")
# the audit trail's bench of study actions (a study runs on no bench; "" is no bench's name)
AUDIT_BENCH = ""
PLOTS = ("study.png", "pareto.png", "fig5_points.png", "index.html")


def _row(svc: Services, study_id: str) -> dict[str, Any]:
    row = svc.repo.study(study_id) if _ID.fullmatch(study_id) else None
    if row is None:
        raise HTTPException(status.HTTP_404_NOT_FOUND, f"no study {study_id!r}")
    return dict(row)


def _out(svc: Services, row: dict[str, Any]) -> StudyOut:
    runner = svc.studies
    folder = runner.out_dir(row["id"])
    fields = {k: row[k] for k in StudyOut.model_fields if k in row and k != "progress"}
    progress = runner.progress(row)
    return StudyOut(**fields, progress=StudyProgress(**progress) if progress else None,
                    plots=[p for p in PLOTS if (folder / p).is_file()])


def _audit(svc: Services, user: User, study_id: str, name: str, new: Any,
           refusal: str | None = None) -> None:
    svc.repo.audit(username=user.username, bench=AUDIT_BENCH, run_id=study_id, name=name,
                   old=None, new=new, accepted=refusal is None, reason=refusal)


@router.get("/files", response_model=list[StudyFileOut])
def list_files(_: Viewer, svc: ServicesDep) -> list[StudyFileOut]:
    return [StudyFileOut(**StudyFiles.describe(f)) for f in svc.study_files.all()]


@router.post("/files", response_model=StudyFileOut, status_code=status.HTTP_201_CREATED,
             responses={422: {"description": "the study file's problem, with its place"},
                        409: {"description": "a study file of that name exists"}})
async def upload_file(user: Operator, svc: ServicesDep,
                      file: Annotated[UploadFile, File()]) -> StudyFileOut:
    raw = await file.read(MAX_STUDY_YAML_BYTES + 1)
    if len(raw) > MAX_STUDY_YAML_BYTES:
        raise HTTPException(status.HTTP_413_CONTENT_TOO_LARGE,
                            f"study file larger than {MAX_STUDY_YAML_BYTES} bytes")
    filename = Path(file.filename or "upload.yaml").name
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise HTTPException(status.HTTP_422_UNPROCESSABLE_CONTENT,
                            f"study file {filename}: not UTF-8 text ({exc.reason} at byte "
                            f"{exc.start})") from None
    try:
        f = svc.study_files.add(text, user.username, filename)
    except StudyError as exc:
        raise HTTPException(status.HTTP_422_UNPROCESSABLE_CONTENT, str(exc)) from None
    except StudyConflict as exc:
        raise HTTPException(status.HTTP_409_CONFLICT, str(exc)) from None
    return StudyFileOut(**StudyFiles.describe(f))


@router.delete("/files/{name}", response_model=Message)
def delete_file(name: str, user: Operator, svc: ServicesDep) -> Message:
    f = svc.study_files.get(name)
    if f is None:
        raise HTTPException(status.HTTP_404_NOT_FOUND, f"no study file {name!r}")
    if f.source != "uploaded":
        raise HTTPException(status.HTTP_409_CONFLICT,
                            f"study file {name!r} is part of the studies folder, not an upload")
    if f.owner != user.username and user.role is not Role.admin:
        raise HTTPException(status.HTTP_403_FORBIDDEN,
                            f"study file {name!r} was uploaded by {f.owner}: they or an admin "
                            "may delete it")
    svc.repo.delete_study_file(name)
    return Message(message=f"study file {name} deleted")


@router.get("", response_model=list[StudyOut])
def list_studies(_: Viewer, svc: ServicesDep) -> list[StudyOut]:
    return [_out(svc, r) for r in svc.repo.studies()]


@router.get("/audit", response_model=list[AuditOut])
def audit(_: Viewer, svc: ServicesDep, limit: Annotated[int, Query(ge=1, le=1000)] = 100,
          offset: Annotated[int, Query(ge=0)] = 0) -> list[AuditOut]:
    return [AuditOut(**row) for row in svc.repo.audit_trail(AUDIT_BENCH, limit, offset)]


def _checked(f: StudyFile) -> Study:
    try:
        return parse_study(f.text, f"study file {f.name}")
    except StudyError as exc:
        raise HTTPException(status.HTTP_422_UNPROCESSABLE_CONTENT, str(exc)) from None


@router.post("", response_model=StudyOut, status_code=status.HTTP_202_ACCEPTED,
             responses={422: {"description": "no such study file, or it does not validate"}})
def launch(body: StudyLaunch, user: Operator, svc: ServicesDep) -> StudyOut:
    """Queue a study of a study file; it starts when fewer than ``study_max_running`` run."""
    f = svc.study_files.get(body.file)
    if f is None:
        known = ", ".join(x.name for x in svc.study_files.all()) or "none"
        raise HTTPException(status.HTTP_422_UNPROCESSABLE_CONTENT,
                            f"file: no study file {body.file!r}; known: {known}")
    study = _checked(f)
    study_id = svc.studies.launch(f, study, user.username)
    _audit(svc, user, study_id, "study.launch", {"file": f.name, "source": f.source})
    return _out(svc, _row(svc, study_id))


@router.get("/{study_id}", response_model=StudyOut)
def get_study(study_id: str, _: Viewer, svc: ServicesDep) -> StudyOut:
    return _out(svc, _row(svc, study_id))


@router.post("/{study_id}/cancel", response_model=StudyOut,
             responses={409: {"description": "the study is not queued or running"}})
def cancel(study_id: str, user: Operator, svc: ServicesDep) -> StudyOut:
    _row(svc, study_id)
    try:
        state = svc.studies.cancel(study_id, user.username)
    except StudyConflict as exc:
        _audit(svc, user, study_id, "study.cancel", None, str(exc))
        raise HTTPException(status.HTTP_409_CONFLICT, str(exc)) from None
    _audit(svc, user, study_id, "study.cancel", state)
    return _out(svc, _row(svc, study_id))


@router.post("/{study_id}/resume", response_model=StudyOut,
             responses={409: {"description": "the study is not cancelled, failed or "
                                             "interrupted"}})
def resume(study_id: str, user: Operator, svc: ServicesDep) -> StudyOut:
    """Queue an ended study again: it runs only the points it lacks."""
    _row(svc, study_id)
    try:
        svc.studies.resume(study_id)
    except StudyConflict as exc:
        _audit(svc, user, study_id, "study.resume", None, str(exc))
        raise HTTPException(status.HTTP_409_CONFLICT, str(exc)) from None
    _audit(svc, user, study_id, "study.resume", "queued")
    return _out(svc, _row(svc, study_id))


@router.delete("/{study_id}", response_model=Message)
def delete_study(study_id: str, user: Operator, svc: ServicesDep) -> Message:
    """Delete an ended study and its folder: the one who launched it or an admin."""
    row = _row(svc, study_id)
    refusal = None
    if row["state"] in ACTIVE:
        refusal = f"study {study_id} is {row['state']}: cancel it first"
    elif row["started_by"] != user.username and user.role is not Role.admin:
        refusal = f"study {study_id} was launched by {row['started_by']}: they or an admin"
    _audit(svc, user, study_id, "study.delete", None, refusal)
    if refusal is not None:
        code = status.HTTP_409_CONFLICT if row["state"] in ACTIVE else status.HTTP_403_FORBIDDEN
        raise HTTPException(code, refusal)
    svc.repo.delete_study(study_id)
    shutil.rmtree(svc.studies.out_dir(study_id), ignore_errors=True)
    return Message(message=f"study {study_id} deleted")


@router.get("/{study_id}/results", response_model=StudyResults)
def results(study_id: str, _: Viewer, svc: ServicesDep,
            offset: Annotated[int, Query(ge=0)] = 0,
            limit: Annotated[int, Query(ge=1, le=1000)] = 200) -> StudyResults:
    """The results table, ``limit`` rows from ``offset``: the final table once the study is
    done, before that the rows so far."""
    import pandas as pd

    row = _row(svc, study_id)
    folder = svc.studies.out_dir(study_id)
    final = folder / "results.parquet"
    complete = row["state"] == "done" and final.is_file()
    try:
        if complete:
            frame = pd.read_parquet(final)
        elif (folder / "results.csv").is_file():
            frame = pd.read_csv(folder / "results.csv", on_bad_lines="skip")
        else:
            frame = pd.DataFrame()
    except (OSError, ValueError) as exc:  # a table being written: no rows yet
        if complete:
            raise HTTPException(status.HTTP_500_INTERNAL_SERVER_ERROR,
                                f"study {study_id}: cannot read its results table: {exc}"
                                ) from None
        frame = pd.DataFrame()
    page = frame.iloc[offset:offset + limit]
    rows = json.loads(page.to_json(orient="records")) if len(page) else []
    return StudyResults(columns=[str(c) for c in frame.columns], rows=rows, total=len(frame),
                        offset=offset, complete=complete)


@router.get("/{study_id}/files/{name}", response_class=FileResponse,
            responses={200: {"content": {t.split(";")[0]: {} for t in SERVED_FILES.values()}},
                       404: {"description": "not (yet) in the study's folder"}})
def study_file(study_id: str, name: str, _: Viewer, svc: ServicesDep) -> FileResponse:
    """A file of the study's folder: ``study.png``, ``pareto.png``, ``fig5_points.png``,
    ``index.html``, ``results.csv``, ``results.parquet``, ``study.log``."""
    _row(svc, study_id)
    if name not in SERVED_FILES:
        raise HTTPException(status.HTTP_404_NOT_FOUND,
                            f"{name!r}: a study serves {', '.join(SERVED_FILES)}")
    path = svc.studies.out_dir(study_id) / name
    if not path.is_file():
        raise HTTPException(status.HTTP_404_NOT_FOUND, f"study {study_id} has no {name} (yet)")
    headers = {"Cache-Control": "no-store"}
    if name == "index.html":  # its own inline style, its pictures, nothing else
        headers["Content-Security-Policy"] = (
            "default-src 'none'; img-src 'self'; style-src 'unsafe-inline'; "
            "base-uri 'none'; form-action 'none'; frame-ancestors 'self'")
    return FileResponse(path, media_type=SERVED_FILES[name], headers=headers)
