# The paper's design question for the P2: degree of hybridisation (EM and battery scaled from
# the vehicle's own maps, ICE kept; docs/vehicle_data.md) on NEDC and WLTC class 3b.
# python -m realtime_worker study studies/p2_doh.yaml
name: p2_doh
description: DoH sweep of the default P2, mild to plug-in
vehicle: golf_gte_p2
cycles: [nedc, wltc_class3b]
dt_s: 0.001
design: {kind: full_factorial}
factors:
  - {path: hybridisation.doh, values: [0.1, 0.2, 0.3, 0.4, 0.5, 0.6]}
objectives: [fuel_l_per_100km_soc_corrected, fuel_l_per_100km]
