# Degree of hybridisation x operating strategy for the P2: the electric-driving power limit
# (strategy.e_drive_power_max_w, in the file's units before DoH scaling) and the SOC target.
name: p2_doh_strategy
description: DoH x e-drive power limit x SOC target, P2, NEDC and WLTC 3b
vehicle: golf_gte_p2
cycles: [nedc, wltc_class3b]
design: {kind: full_factorial}
factors:
  - {path: hybridisation.doh, values: [0.15, 0.3, 0.45]}
  - {path: strategy.e_drive_power_max_w, values: [6000, 12000, 20000]}
  - {path: params.soc_target, values: [0.51, 0.55]}   # at least soc_load_increase_off + deadband
objectives: [fuel_l_per_100km_soc_corrected, fuel_l_per_100km]
