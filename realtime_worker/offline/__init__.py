"""``python -m realtime_worker simulate``: one drive cycle as fast as possible, no bench.

- ``simulate``: the run, its conventional twin, summary.json and timeseries.parquet.
- ``plots``: the PNG figures of an offline run (matplotlib).

May import ``contract``, ``model``, ``io`` and ``setup``; never ``runtime`` or ``bench``.
"""
