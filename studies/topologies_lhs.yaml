# The three hybrid topologies over a latin hypercube of mass and SOC target on the NEDC.
name: topologies_lhs
description: topology x mass x SOC target, latin hypercube
vehicle: golf_gte_p2
cycles: [nedc]
design: {kind: latin_hypercube, samples: 24, seed: 1}
factors:
  - {path: vehicle, values: [golf_gte_p2, prius3_power_split, qashqai_epower_series]}
  - {path: body.mass_kg, range: [1350, 1850]}
  - {path: params.soc_target, range: [0.5, 0.6]}
objectives: [fuel_l_per_100km_soc_corrected]
