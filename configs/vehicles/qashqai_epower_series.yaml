# Series hybrid modelled on the Nissan Qashqai e-POWER (J12, 2022): the 1.5 l three-cylinder
# turbo (116 kW / 156 PS) drives only the generator; the 140 kW / 330 Nm traction machine
# alone drives the front wheels; 2.1 kWh Li-ion battery. Published WLTP combined:
# 5.3 l/100 km, 119 g CO2/km. Figures, sources and estimates: docs/vehicle_data.md (Qashqai).
name: qashqai_epower_series
description: Series HEV, Qashqai e-POWER-like, ICE on its optimal line (load following)
sources:
  - docs/vehicle_data.md
topology: series
conventional_twin: qashqai_conventional.yaml
soc_init: 0.55  # the SOC control's target (strategy.soc_target)
body:
  mass_kg: 1750            # estimate: kerb ~1.66 t + 75 kg driver + WLTP load share
  rot_mass_coeff: 1.02     # wheels, brakes, axle; ICE, MG1 and MG2 are explicit
  f_r0: 0.0085             # estimate (235/55 R18 touring tyres)
  f_r1_s_m: 5.0e-5
  f_r4_s4_m4: 2.5e-9
  drag_coeff: 0.30         # estimate (compact SUV)
  frontal_area_m2: 2.55    # estimate
  air_density_kg_m3: 1.2
  gravity_m_s2: 9.81
  wheel_radius_m: 0.35     # 235/55 R18, dynamic
  brake_force_max_n: 17200 # ~1 g at test mass
driver:
  kp_n_per_mps: 8000
  ki_n_per_m: 1600
  kd_n_s_per_m: 0
  integral_limit_n: 2500
  preview_s: 0.0
  standstill_brake: 0.3
ice:
  # the 1.4 TSI map set scaled to 116 kW (Willans scaling, model/sizing.py): an ESTIMATE of
  # the KR15DDT variable-compression engine's map
  maps: maps/ice_1p4tsi
  scale_power: 1.0545
  displacement_m3: 1.497e-3
  inertia_kg_m2: 0.12
  idle_speed_rpm: 1000
  max_speed_rpm: 6000
  firing_speed_rpm: 400
  tau_manifold_s: 0.05
  tau_turbo_low_s: 0.6
  tau_turbo_high_s: 0.2
  turbo_speed_low_rpm: 1200
  turbo_speed_high_rpm: 3500
  naturally_aspirated_share: 0.6
  idle_kp_nm_s: 0.6
  idle_ki_nm: 3.0
  fuel_lhv_j_kg: 42.7e6
  fuel_density_kg_l: 0.745
  co2_per_fuel_kg_kg: 3.17
em:  # MG2, the traction machine: the 75 kW map set at its 330 Nm, speeds x 1.867 -> 140 kW
  maps: maps/em_75kw
  scale_torque: 1.0
  scale_speed: 1.8667
  inertia_kg_m2: 0.05
  max_speed_rpm: 13000
mg1:  # the generator (estimate): the 75 kW map set scaled to 140 Nm / 120 kW
  maps: maps/em_75kw
  scale_torque: 0.4242
  scale_speed: 3.771
  inertia_kg_m2: 0.02
  max_speed_rpm: 13000
series:
  generator_ratio: 2.0      # estimate: the "increaser" gear, MG1 at twice the ICE speed
  traction_ratio: 10.0      # estimate: MG2 at ~12,900 rpm at the 170 km/h top speed
  shaft_inertia_kg_m2: 0.01
battery:
  maps: maps/battery_8p7kwh   # its power limits scaled to ~51 kW (ESTIMATE)
  scale_power: 0.6
  energy_nom_kwh: 2.1
  eta_charge: 0.95
  eta_discharge: 0.95
  soc_min: 0.30
  soc_max: 0.80
  aux_power_w: 300
strategy:
  # the power split's strategy with the series' ICE request (model/series.py)
  e_drive_power_max_w: 12000
  e_drive_speed_max_kmh: 60
  e_drive_hysteresis_w: 4000
  start_reserve_nm: 0
  soc_edrive_min: 0.40
  soc_load_increase_on: 0.45   # thermostat: the ICE starts below this effective SOC ...
  soc_load_increase_off: 0.52  # ... and stops above this
  soc_target: 0.55               # SOC control: towards this effective SOC
  soc_target_kinetic_share: 0.5  # of the kinetic energy braking to rest brings back
  soc_control_gain_w: 2500       # charging power per 1 % SOC below the target
  soc_control_deadband: 0.005
  load_reduction_power_max_w: 10000  # discharging power (ICE load taken over) at most
  soc_ice_start_for_charge: 0.45
  load_increase_torque_nm: 0
  load_increase_load_share: 0.7
  load_increase_power_max_w: 12000  # charging power at most
  soc_boost_min: 0.40
  soc_standstill_charge: 0.30
  standstill_charge_speed_rpm: 1200
  standstill_charge_torque_nm: 0
  ice_min_on_s: 5
  regen_speed_min_kmh: 5
  recuperation_brake_force_n: 300
  k0_start_capacity_nm: 1
  genset_thermostat_power_w: 0  # 0 = load following; e.g. 25000 = thermostat at 25 kW
