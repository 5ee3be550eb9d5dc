"""The FMU store: FMUs an admin uploaded, checked, kept by the sha256 of their file.

Boundary: file access under ``data/fmus/`` only (``<sha256>.fmu``); the records (name, FMI
version, platforms, mapping YAML, who uploaded it) are the ``fmus`` table (``backend/repos.py``).
A run names a stored FMU by its sha256 (``RunSpec.fmu``); the start route sends the file's
bytes and the mapping's text to the worker, which checks the hash before it loads anything
(``realtime_worker/runtime/fmu_cache.py``).

An upload is refused, with every reason found, unless it is a zip archive whose
modelDescription.xml fmpy reads and validates, of an FMI version the ICE slot runs, with a
co-simulation interface, with a binary for the workers' platform, and whose variables fit
the mapping YAML uploaded with it (``realtime_worker.io.fmu_ice.check_model_description``,
the check the worker runs again before a run). When it also has a binary for the backend's
own platform, it is tried in a probe process (``realtime_worker.io.fmu_probe``: load,
instantiate, initialise, a few steps, terminate): an FMU that crashes, fails or hangs there
is refused with what happened and where; the backend's process never loads it.
"""

from __future__ import annotations

import hashlib
import os
import tempfile
import zipfile
import zlib
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from realtime_worker.io.fmu_ice import (
    FmuMappingError,
    check_model_description,
    parse_mapping,
)
from realtime_worker.io.fmu_probe import DEFAULT_TIMEOUT_S, FmuProbeFailed, probe_fmu


class FmuInvalid(ValueError):
    """The upload is not a usable FMU; ``problems`` lists every reason."""

    def __init__(self, problems: list[str]) -> None:
        super().__init__("; ".join(problems))
        self.problems = problems


@dataclass(frozen=True, slots=True)
class FmuFacts:
    """What the check read from an FMU's modelDescription.xml and archive."""

    fmi_version: str
    model_name: str
    platforms: tuple[str, ...]


def _platforms(path: Path) -> tuple[str, ...]:
    from fmpy import supported_platforms  # type: ignore[import-untyped]

    return tuple(supported_platforms(str(path)))


def check_fmu(path: Path, mapping_yaml: str, platform: str,
              probe_timeout_s: float = DEFAULT_TIMEOUT_S) -> FmuFacts:
    """Check the FMU file at ``path`` with its mapping, and probe it if it has a binary for
    this machine (``probe_timeout_s``); raises FmuInvalid naming each problem."""
    if not zipfile.is_zipfile(path):
        raise FmuInvalid(["not a zip archive (an FMU is a zip file holding "
                          "modelDescription.xml and its binaries)"])
    try:
        with zipfile.ZipFile(path) as z:
            bad = z.testzip()
    except (zipfile.BadZipFile, OSError, EOFError, zlib.error) as exc:
        raise FmuInvalid([f"corrupt zip archive: {exc}"]) from None
    if bad is not None:
        raise FmuInvalid([f"corrupt zip archive: member {bad!r} fails its CRC check"])
    try:
        mapping = parse_mapping(mapping_yaml, "uploaded with the FMU")
    except ValueError as exc:
        raise FmuInvalid([str(exc)]) from None
    problems: list[str] = []
    try:
        md: Any = check_model_description(path, mapping)
    except FmuMappingError as exc:
        problems += exc.problems
        md = None
    if md is not None or not any(p.startswith("not a readable FMU") for p in problems):
        found = _platforms(path)
        if platform not in found:
            problems.append(f"no binary for the workers' platform {platform} (the FMU has "
                            f"{', '.join(found) or 'none'})")
    if problems:
        raise FmuInvalid(problems)
    found = _platforms(path)
    if _own_platform() in found:
        try:
            probe_fmu(path, mapping, probe_timeout_s, label="upload")
        except FmuProbeFailed as exc:
            raise FmuInvalid([f"tried in a probe process: {exc.reason}"]) from None
    return FmuFacts(md.fmiVersion, str(md.modelName or ""), found)


def _own_platform() -> str:
    from fmpy import platform

    return str(platform)


class FmuStore:
    """``data/fmus/<sha256>.fmu``: checked uploads, read back for the worker."""

    def __init__(self, folder: Path, platform: str,
                 probe_timeout_s: float = DEFAULT_TIMEOUT_S) -> None:
        self.folder = folder
        self.platform = platform
        self.probe_timeout_s = probe_timeout_s

    def path(self, sha256: str) -> Path:
        return self.folder / f"{sha256}.fmu"

    def add(self, data: bytes, mapping_yaml: str) -> tuple[str, FmuFacts]:
        """Check ``data`` (with its mapping) and keep it: (its sha256, what the check read);
        raises FmuInvalid."""
        self.folder.mkdir(parents=True, exist_ok=True)
        fd, name = tempfile.mkstemp(suffix=".fmu.part", dir=self.folder)
        tmp = Path(name)
        try:
            with os.fdopen(fd, "wb") as f:
                f.write(data)
            facts = check_fmu(tmp, mapping_yaml, self.platform, self.probe_timeout_s)
            sha = hashlib.sha256(data).hexdigest()
            tmp.replace(self.path(sha))
            return sha, facts
        finally:
            tmp.unlink(missing_ok=True)

    def read(self, sha256: str) -> bytes:
        """The stored file, checked against its name; raises FmuInvalid if it changed."""
        data = self.path(sha256).read_bytes()
        got = hashlib.sha256(data).hexdigest()
        if got != sha256:
            raise FmuInvalid([f"stored FMU {sha256}: its file now hashes to {got} (changed on "
                              "the backend's disk); delete it and upload it again"])
        return data

    def delete(self, sha256: str) -> None:
        self.path(sha256).unlink(missing_ok=True)
