"""/api/fmus: the FMU store. Admins upload (checked, kept by sha256) and delete; operators list.

An upload is a multipart form: ``file`` (the .fmu), ``mapping`` (its variable-mapping YAML,
``realtime_worker/io/fmu_ice.py``) and an optional ``name`` (default: the FMU's model name).
A refused upload is a 422 whose detail lists every problem found (``backend/fmu_store.py``).
"""

from __future__ import annotations

import re
from typing import Annotated

from fastapi import APIRouter, File, Form, HTTPException, UploadFile, status
from starlette.concurrency import run_in_threadpool

from backend.deps import Admin, ServicesDep, require
from backend.fmu_store import FmuInvalid
from backend.repos import Role, User
from backend.schemas import FmuOut, Message
from realtime_worker.contract import MAX_FMU_MAPPING_BYTES
from realtime_worker.contract.runspec import SHA256_PATTERN

router = APIRouter(prefix="/api/fmus", tags=["fmus"])
_SHA = re.compile(SHA256_PATTERN)
_NAME = re.compile(r"^[\w .()+-]{1,64}$")


def _checked_sha(sha256: str) -> str:
    if _SHA.fullmatch(sha256) is None:
        raise HTTPException(status.HTTP_422_UNPROCESSABLE_CONTENT,
                            "an FMU is named by its sha256: 64 lowercase hex digits")
    return sha256


@router.get("", response_model=list[FmuOut])
def list_fmus(_: Annotated[User, require(Role.operator)], svc: ServicesDep) -> list[FmuOut]:
    return [FmuOut(**item) for item in svc.repo.fmus()]


@router.post("", response_model=FmuOut, status_code=status.HTTP_201_CREATED,
             responses={422: {"description": "every reason the FMU or its mapping is refused"}})
async def upload_fmu(user: Admin, svc: ServicesDep, file: Annotated[UploadFile, File()],
                     mapping: Annotated[UploadFile, File()],
                     name: Annotated[str | None, Form(max_length=64)] = None) -> FmuOut:
    limit = svc.settings.fmu_max_bytes
    data = await file.read(limit + 1)
    if len(data) > limit:
        raise HTTPException(status.HTTP_413_CONTENT_TOO_LARGE,
                            f"FMU larger than {limit} bytes")
    raw = await mapping.read(MAX_FMU_MAPPING_BYTES + 1)
    if len(raw) > MAX_FMU_MAPPING_BYTES:
        raise HTTPException(status.HTTP_413_CONTENT_TOO_LARGE,
                            f"mapping larger than {MAX_FMU_MAPPING_BYTES} bytes")
    try:
        mapping_yaml = raw.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise HTTPException(status.HTTP_422_UNPROCESSABLE_CONTENT, {"problems": [
            f"mapping: not UTF-8 text ({exc.reason} at byte {exc.start})"]}) from None
    if name is not None and _NAME.fullmatch(name) is None:
        raise HTTPException(status.HTTP_422_UNPROCESSABLE_CONTENT,
                            "name: 1-64 letters, digits, spaces or . _ - + ( )")
    try:  # unzips and reads the FMU: off the event loop
        sha, facts = await run_in_threadpool(svc.fmus.add, data, mapping_yaml)
    except FmuInvalid as exc:
        raise HTTPException(status.HTTP_422_UNPROCESSABLE_CONTENT,
                            {"problems": exc.problems}) from None
    if svc.repo.fmu(sha) is not None:
        raise HTTPException(status.HTTP_409_CONFLICT, f"FMU {sha} is stored already")
    svc.repo.add_fmu(sha, name or facts.model_name or (file.filename or "fmu")[:64],
                     len(data), facts.fmi_version, facts.model_name, list(facts.platforms),
                     mapping_yaml, user.username)
    item = svc.repo.fmu(sha)
    assert item is not None
    return FmuOut(**item)


@router.delete("/{sha256}", response_model=Message)
def delete_fmu(sha256: str, _: Admin, svc: ServicesDep) -> Message:
    if svc.repo.fmu(_checked_sha(sha256)) is None:
        raise HTTPException(status.HTTP_404_NOT_FOUND, f"no stored FMU {sha256}")
    svc.repo.delete_fmu(sha256)
    svc.fmus.delete(sha256)
    return Message(message=f"FMU {sha256} deleted")
