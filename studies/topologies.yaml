# Fig. 5's comparison as a study: the four topologies on NEDC and WLTC class 3b, fuel and the
# charge balance side by side (one Fig. 5 of them: `python -m realtime_worker compare`).
name: topologies
description: conventional, parallel P2, power split and series on NEDC and WLTC 3b
vehicle: golf_gte_p2
cycles: [nedc, wltc_class3b]
factors:
  - {path: vehicle, values: [golf_tsi_conventional, golf_gte_p2, prius3_power_split,
                             qashqai_epower_series]}
objectives: [fuel_l_per_100km, electric_energy_kwh]
