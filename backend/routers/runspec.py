"""/api/runspec/schema: the JSON Schema of a run start body (the console's start form)."""

from __future__ import annotations

from typing import Any

from fastapi import APIRouter

from backend.deps import Viewer
from realtime_worker.contract.runspec import RunSpec

router = APIRouter(prefix="/api/runspec", tags=["runs"])


@router.get("/schema")
def runspec_schema(_: Viewer) -> dict[str, Any]:
    """The RunSpec's JSON Schema: types, enum values, bounds, defaults, descriptions, and per
    field ``x-applies-when`` (the values of other fields with which it applies)."""
    return RunSpec.model_json_schema()
