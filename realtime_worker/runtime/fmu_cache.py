"""The worker's copies of stored FMUs: ``data/fmus/<sha256>.fmu``, checked before every use.

Boundary: file access under the worker's own ``fmus`` folder only. An FMU reaches the worker
only from the backend's FMU store, in its start request: ``spec.fmu`` names it by the sha256
of its file and ``fmu_bytes`` carries the file (``contract/rpc.py``). Bytes that do not hash to
the name are refused before anything is written, unzipped or loaded; the copy is kept by its
hash and hashed again before each run that uses it (a copy changed on disk is replaced by the
request's checked bytes). No path from a request is ever opened.

Before the worker loads an FMU's library into its own process (a stored FMU or the vehicle's
own), ``probe_once`` tries it in a probe process (``io/fmu_probe.py``): a crash, an error or a
hang there refuses the start and this process stays up. Verdicts are kept by the FMU file's
sha256 and the mapping for the life of the process: a good FMU is probed once per worker
boot, a crashing one is refused again without a probe; a timeout is not kept (a busy machine
may cause it).
"""

from __future__ import annotations

import hashlib
import os
from pathlib import Path

from realtime_worker import contract as c
from realtime_worker.contract.runspec import IceModel
from realtime_worker.io.fmu_ice import check_model_description
from realtime_worker.io.fmu_probe import FmuProbeFailed, probe_fmu
from realtime_worker.runtime.results_server import file_sha256
from realtime_worker.setup.build import IceChoice, RunFmu
from realtime_worker.setup.run_inputs import BadStartRequest

# (FMU file sha256, mapping as JSON) -> None (the probe passed) or why it was refused
_VERDICTS: dict[tuple[str, str], str | None] = {}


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


def probe_once(choice: IceChoice, timeout_s: float, dt_s: float) -> None:
    """Probe the run's FMU unless this process did already (module docstring); raises
    ValueError (FmuMappingError, FmuProbeFailed) naming why it is refused. A choice without an
    FMU, or whose file is missing (the run's build names that), is left alone."""
    path = choice.fmu_path
    if choice.model is not IceModel.FMU or path is None or not path.is_file():
        return
    mapping = choice.fmu_mapping()
    check_model_description(path, mapping)  # its problems as the run's build names them
    key = (file_sha256(path), mapping.model_dump_json())
    if key in _VERDICTS:
        known = _VERDICTS[key]
        if known is not None:
            raise ValueError(known)
        return
    try:
        probe_fmu(path, mapping, timeout_s, dt_s)
    except FmuProbeFailed as exc:
        if not exc.timed_out:
            _VERDICTS[key] = str(exc)
        raise
    _VERDICTS[key] = None
