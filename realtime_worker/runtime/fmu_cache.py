"""The worker's copies of stored FMUs: ``data/fmus/<sha256>.fmu``, checked before every use.

Boundary: file access under the worker's own ``fmus`` folder only. An FMU reaches the worker
only from the backend's FMU store, in its start request: ``spec.fmu`` names it by the sha256
of its file and ``fmu_bytes`` carries the file (``contract/rpc.py``). Bytes that do not hash to
the name are refused before anything is written, unzipped or loaded; the copy is kept by its
hash and hashed again before each run that uses it (a copy changed on disk is replaced by the
request's checked bytes). No path from a request is ever opened.
"""

from __future__ import annotations

import hashlib
import os
from pathlib import Path

from realtime_worker import contract as c
from realtime_worker.runtime.results_server import file_sha256
from realtime_worker.setup.build import RunFmu
from realtime_worker.setup.run_inputs import BadStartRequest


def stored_fmu(args: c.StartArgs, fmus_dir: Path) -> RunFmu | None:
    """The start request's stored FMU as the worker's checked copy, or None (no ``spec.fmu``);
    raises BadStartRequest when the bytes are not the FMU the spec names."""
    sha = args.spec.fmu
    if sha is None:
        return None
    data, mapping = args.fmu_bytes, args.fmu_mapping
    if data is None or mapping is None:  # the contract decodes them together: a caller's bug
        raise BadStartRequest(f"stored FMU {sha}: its bytes and mapping were not sent")
    got = hashlib.sha256(data).hexdigest()
    if got != sha:
        raise BadStartRequest(f"stored FMU {sha} refused: the {len(data)} bytes received hash "
                              f"to {got} (corrupt or tampered); nothing was loaded")
    path = fmus_dir / f"{sha}.fmu"
    if not (path.is_file() and file_sha256(path) == sha):
        fmus_dir.mkdir(parents=True, exist_ok=True)
        tmp = path.with_suffix(f".part{os.getpid()}")
        tmp.write_bytes(data)
        tmp.replace(path)
    return RunFmu(path, mapping_yaml=mapping)
