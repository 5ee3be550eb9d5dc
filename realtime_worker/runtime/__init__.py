"""``python -m realtime_worker serve``: the 1 kHz worker of one test bench.

- ``serve``: the command line; ``worker``: the worker process (zenoh rpc, runs, status);
  ``commands``: what each rpc does; ``supervisor``: the run-state transitions.
- ``run_resources``: what one run owns (simulation, recorder, parameters, limits) and its
  end (MDF4, run.json); ``run_context``: a run in named parts; ``param_edits``: live edits.
- ``loop``: the paced step loop; ``limits``: limit monitoring; ``transport``: the zenoh side
  (telemetry, status, rpc mailbox).
- ``recorder``: the crash-safe journal; ``mdf_export``: journal -> verified MDF4, recovery.
- ``bench_config``: the bench file (``configs/benches/*.yaml``); ``results_server``: the
  finished runs' files served to the backend over zenoh (chunked, sha256).

May import every layer below it (``bench``, ``setup``, ``io``, ``model``, ``contract``);
never ``offline`` (import-linter, pyproject.toml).
"""
