"""Build hook: the model (realtime_worker/model, pure and mypy-strict) compiled with mypyc.

The same source runs compiled (the default: ~10x less time per step) or as plain Python:
``HEVBENCH_PURE_PYTHON=1`` at install time builds nothing; at run time it makes
``realtime_worker`` import the sources even where compiled modules exist (debugging,
coverage). Everything else of the package is in pyproject.toml.
"""

from __future__ import annotations

import os
from pathlib import Path

from setuptools import setup

MODEL = Path("realtime_worker") / "model"


def _ext_modules() -> list[object]:
    if os.environ.get("HEVBENCH_PURE_PYTHON") == "1":
        return []
    from mypyc.build import mypycify

    sources = sorted(str(p) for p in MODEL.glob("*.py") if p.name != "__init__.py")
    return list(mypycify(sources, opt_level="3", group_name="hevbench_model"))


setup(ext_modules=_ext_modules())
