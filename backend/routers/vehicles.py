"""/api/vehicles: the vehicle configurations a run can use (configs/vehicles/*.yaml), with
their topology and description; a file that does not validate is listed with the reason
(a run naming it is refused by the worker with the same message)."""

from __future__ import annotations

from pathlib import Path

from fastapi import APIRouter

from backend.deps import ServicesDep, Viewer
from backend.schemas import VehicleOut
from realtime_worker.io.vehicle_files import VehicleConfigError, read_vehicle

router = APIRouter(prefix="/api/vehicles", tags=["vehicles"])


def _vehicle(p: Path) -> VehicleOut:
    try:
        cfg = read_vehicle(p)
    except VehicleConfigError as exc:
        return VehicleOut(name=p.stem, error=str(exc).replace(str(p), p.name))
    return VehicleOut(name=p.stem, topology=cfg.topology, description=cfg.description)


@router.get("", response_model=list[VehicleOut])
def list_vehicles(_: Viewer, svc: ServicesDep) -> list[VehicleOut]:
    return [_vehicle(p) for p in sorted(svc.settings.vehicles_dir.glob("*.yaml"))]
