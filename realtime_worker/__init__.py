"""hevbench's worker package: the model, the bench link, the real-time loop, the offline runner.

The model (``realtime_worker.model``) is compiled with mypyc at install time (setup.py). Which
build runs is decided here, once, before any model module is imported:

* compiled, when every compiled module is newer than its source;
* the Python source when ``HEVBENCH_PURE_PYTHON=1`` is set (debugging, coverage), or when a
  source changed after the build (a stale build is never run: the source is, with a warning;
  ``make install`` compiles again). Always all model modules the same way: the compiled
  modules of one group call each other directly, a mix would not be the same model.

``model_build()`` says which one this process runs ("compiled" / "python").
"""

from __future__ import annotations

import os
import sys
import warnings
from collections.abc import Sequence
from importlib.abc import MetaPathFinder
from importlib.machinery import (
    EXTENSION_SUFFIXES,
    SOURCE_SUFFIXES,
    FileFinder,
    ModuleSpec,
    SourceFileLoader,
)
from pathlib import Path
from types import ModuleType

_MODEL = Path(__file__).resolve().parent / "model"
_PREFIX = "realtime_worker.model."


def _stale_modules() -> list[str]:
    """Model sources newer than their compiled module (none compiled: empty)."""
    stale = []
    for src in _MODEL.glob("*.py"):
        if src.name == "__init__.py":
            continue
        built = [p for suf in EXTENSION_SUFFIXES if (p := src.with_name(src.stem + suf)).exists()]
        if built and src.stat().st_mtime > max(b.stat().st_mtime for b in built):
            stale.append(src.name)
    return sorted(stale)


class _SourceOnly(MetaPathFinder):
    """Finds ``realtime_worker.model.*`` as Python source only, past any compiled module."""

    def find_spec(self, fullname: str, path: Sequence[str] | None,
                  target: ModuleType | None = None) -> ModuleSpec | None:
        if not fullname.startswith(_PREFIX) or path is None:
            return None
        for entry in path:
            spec = FileFinder(entry, (SourceFileLoader, SOURCE_SUFFIXES)).find_spec(fullname)
            if spec is not None:
                return spec
        return None


def _choose() -> str:
    compiled = any(_MODEL.glob("*" + EXTENSION_SUFFIXES[0]))
    if os.environ.get("HEVBENCH_PURE_PYTHON") == "1":
        reason = None
    elif not compiled:
        return "python"
    elif stale := _stale_modules():
        reason = (f"realtime_worker/model changed since it was compiled ({', '.join(stale)}): "
                  "running the Python source; `make install` compiles it again")
    else:
        return "compiled"
    if reason:
        warnings.warn(reason, RuntimeWarning, stacklevel=2)
    sys.meta_path.insert(0, _SourceOnly())
    return "python"


_BUILD = _choose()


def model_build() -> str:
    """"compiled" (mypyc) or "python": the model this process runs."""
    return _BUILD
