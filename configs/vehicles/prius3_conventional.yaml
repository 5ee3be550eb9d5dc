# Conventional twin of prius3_power_split: the same body (aero, tyres), the same ICE map and
# its ICE idling at stops, with the 6-speed DCT of golf_tsi_conventional (final drive scaled
# to this wheel radius) instead of the planetary, MG1, MG2 and battery. Mass: the hybrid's
# less 100 kg for battery, machines and inverter (ESTIMATE). docs/vehicle_data.md.
name: prius3_conventional
description: Conventional twin of the Prius-like power split (same body and ICE, DCT6)
sources:
- docs/vehicle_data.md
topology: conventional
body:
  mass_kg: 1355
  rot_mass_coeff: 1.02
  f_r0: 0.0075
  f_r1_s_m: 5.0e-05
  f_r4_s4_m4: 2.5e-09
  drag_coeff: 0.25
  frontal_area_m2: 2.24
  air_density_kg_m3: 1.2
  gravity_m_s2: 9.81
  wheel_radius_m: 0.307
  brake_force_max_n: 13300.0
driver:
  kp_n_per_mps: 8000
  ki_n_per_m: 1600
  kd_n_s_per_m: 0
  integral_limit_n: 2500
  preview_s: 0.0
  standstill_brake: 0.3
ice:
  maps: maps/ice_1p4tsi
  scale_power: 0.6636
  displacement_m3: 0.001798
  inertia_kg_m2: 0.12
  idle_speed_rpm: 750
  max_speed_rpm: 5200
  firing_speed_rpm: 400
  tau_manifold_s: 0.05
  tau_turbo_low_s: 0.1
  tau_turbo_high_s: 0.1
  turbo_speed_low_rpm: 1200
  turbo_speed_high_rpm: 3500
  naturally_aspirated_share: 1.0
  idle_kp_nm_s: 0.6
  idle_ki_nm: 3.0
  fuel_lhv_j_kg: 42.7e6
  fuel_density_kg_l: 0.745
  co2_per_fuel_kg_kg: 3.17
  accessory_power_w: 300
  alternator_efficiency: 0.65
driving_clutch:
  capacity_max_nm: 600
  ramp_nm_s: 8000
gearbox:
  kind: dct
  ratios:
  - 3.46
  - 2.05
  - 1.3
  - 0.92
  - 0.76
  - 0.62
  final_drive: 4.107
  loss_maps: maps/dct6
  upshift_rpm_at_pedal0: 1500
  upshift_rpm_at_pedal1: 4500
  downshift_rpm_at_pedal0: 1000
  downshift_rpm_at_pedal1: 2500
  min_input_speed_rpm: 1000
  torque_phase_s: 0.15
  sync_tau_s: 0.15
  neutral_time_s: 0.3
  min_gear_hold_s: 1.0
  cold_loss: co2mpas
  oil_ambient_w_k: 3.0
  oil_ambient_w_k_per_mps: 0.3
