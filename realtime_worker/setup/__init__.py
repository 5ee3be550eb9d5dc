"""Building a run's Simulation from its request, the same for the offline runner and the worker.

- ``build``: the ICE model choice (map, thermal, FMU) and ``build_simulation``, which hands the
  Simulation the run's ICE variant.
- ``run_inputs``: the vehicle cache and the cycle argument (built-in name, CSV, ``@a:b`` slice).
- ``run_tables``: recorded channels and live parameters as data; ``param_store``: the store
  that checks parameter edits against their definitions (offline ``--params`` and the worker).

May import ``contract``, ``model`` and ``io`` (import-linter, pyproject.toml).
"""
