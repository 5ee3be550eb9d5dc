"""Files the worker and the backend read: validated at the edge, turned into plain objects.

- ``vehicle_files``: vehicle YAML (``configs/vehicles/``) -> ``model.params.VehicleParams``.
- ``map_files``: component maps (``maps/``) -> ``model.maps`` tables.
- ``cycle_files``: drive-cycle CSV files and the built-in cycle library (``cycles/``).
- ``study_files``: design-study YAML (``studies/``): the schema, checked (vehicles, cycles).
- ``fmu_ice``: an ICE as an FMI 2.0 or 3.0 FMU with its variable-mapping YAML (fmpy).
- ``fmu_probe``: an FMU tried in a child process before any process of ours loads it.
- ``zenoh_config``: zenoh session settings (explicit endpoints, no multicast scouting).
- ``yaml_unique``: YAML loading that refuses duplicate keys.

May import ``contract`` and ``model`` only (import-linter, pyproject.toml).
"""
