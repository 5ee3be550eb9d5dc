# Conventional twin of golf_gte_p2: same body, engine and DCT, no EM, battery or K0
# (Golf 1.4 TSI 150 PS DSG-like). The ICE idles at stops (no start-stop).
# Figures and their sources: docs/vehicle_data.md (estimates are marked there).
name: golf_tsi_conventional
description: Conventional twin of the default HEV (ICE + DCT only)
sources:
  - docs/vehicle_data.md
topology: conventional
body:
  mass_kg: 1415            # kerb mass 1340 kg + 75 kg driver (test mass)
  rot_mass_coeff: 1.03     # wheels, brakes, axle; ICE and EM inertias are explicit
  f_r0: 0.0085
  f_r1_s_m: 5.8e-5
  f_r4_s4_m4: 2.7e-9
  drag_coeff: 0.30
  frontal_area_m2: 2.19
  air_density_kg_m3: 1.2
  gravity_m_s2: 9.81
  wheel_radius_m: 0.308    # 225/45 R17
  brake_force_max_n: 13900 # ~1 g at test mass
driver:
  kp_n_per_mps: 8000
  ki_n_per_m: 1600
  kd_n_s_per_m: 0
  integral_limit_n: 2500
  preview_s: 0.0
  standstill_brake: 0.3
ice:
  maps: maps/ice_1p4tsi
  displacement_m3: 1.395e-3
  inertia_kg_m2: 0.15
  idle_speed_rpm: 750
  max_speed_rpm: 6500
  firing_speed_rpm: 400
  tau_manifold_s: 0.05
  tau_turbo_low_s: 0.8
  tau_turbo_high_s: 0.2
  turbo_speed_low_rpm: 1200
  turbo_speed_high_rpm: 3500
  naturally_aspirated_share: 0.55
  idle_kp_nm_s: 0.6
  idle_ki_nm: 3.0
  fuel_lhv_j_kg: 42.7e6
  fuel_density_kg_l: 0.745
  co2_per_fuel_kg_kg: 3.17
  accessory_power_w: 300     # same 12 V load as the hybrid's DC/DC supplies
  alternator_efficiency: 0.65
driving_clutch:
  capacity_max_nm: 600
  ramp_nm_s: 8000
gearbox:
  kind: dct
  ratios: [3.46, 2.05, 1.30, 0.92, 0.76, 0.62]
  final_drive: 4.12
  loss_maps: maps/dct6
  upshift_rpm_at_pedal0: 1500
  upshift_rpm_at_pedal1: 4500
  downshift_rpm_at_pedal0: 1000
  downshift_rpm_at_pedal1: 2500
  min_input_speed_rpm: 1000
  torque_phase_s: 0.15
  # input speed synchronisation of a gear change (the ECU's torque intervention): the 1-2
  # upshift slows the ICE by ~1100 rpm in about this time constant (the conventional ECU's
  # earlier fixed 0.15 s)
  sync_tau_s: 0.15
  neutral_time_s: 0.3
  min_gear_hold_s: 1.0
  # gearbox oil with the thermal ICE (docs/thermal_model.md, "Gearbox oil"): cold-gearbox
  # extra loss co2mpas | off; heat capacity (default: CO2MPAS's for this engine, 31.7 kJ/K)
  # and cooling to ambient G = w_k + w_k_per_mps x speed (ESTIMATES)
  cold_loss: co2mpas
  # oil_heat_capacity_j_k: 31655
  oil_ambient_w_k: 3.0
  oil_ambient_w_k_per_mps: 0.3
