# Fuel against electric power for the P2: NSGA-II (optuna) searches the degree of
# hybridisation and the SOC control's target and gain for the Pareto front of SOC-corrected
# fuel on the NEDC and the DoH (the share of electric power, a proxy of the electrics' cost).
# python -m realtime_worker study studies/p2_doh_nsga2.yaml
name: p2_doh_nsga2
description: NSGA-II over DoH and SOC control, fuel vs DoH
vehicle: golf_gte_p2
cycles: [nedc]
dt_s: 0.001
design: {kind: nsga2, trials: 40, population: 10, seed: 1}
factors:
  - {path: hybridisation.doh, range: [0.1, 0.6]}
  - {path: params.soc_control_gain_w, range: [4000, 20000]}
  - {path: params.soc_target, values: [0.51, 0.53, 0.55]}
objectives: [fuel_l_per_100km_soc_corrected, degree_of_hybridisation]
