# A small scenario for tests and quick checks: 5 vehicles on 100 m, K = 3, slow CPUs
# and a 6 J energy budget so that constraints (7) and (9) bind: after the local data's
# 4 J, 2 J carry one link of at least the minimum rate (one frame per interval at
# r_min, 0.3 x 400 = 120 Mbit/s) into each receiver. (It had 5 J before the minimum
# rate; 1 J carries no link of that rate.) Same units reading as paper_default.yaml
# (see optimizer/scenario.py and docs/optimizer.md).
name: small
seed: 3

road:
  length_m: 100
  lanes_per_direction: 3
  lane_width_m: 3.5
  shoulder_width_m: 3.0

traffic:
  vehicles: 5
  speed_kmh: [0, 50]
  parked_cars: 2
  pedestrians: 2
  vehicle_length_m: 4.5
  vehicle_width_m: 1.8
  pedestrian_size_m: 0.6
  min_gap_m: 2.0

sensing:
  range_m: 40
  resolution_m_per_px: 0.5
  noise_std_m: 0.1
  noise_growth_m_per_m: 0.01
  heading_noise_rad: 0.02
  min_visible_fraction: 0.4

channel:
  carrier_GHz: 5.9
  bandwidth_MHz: 100
  subchannels: 3
  tx_power_mW: 8
  noise_psd_dBm_per_Hz: -174
  interference_dB: 4
  noise_figure_dB: 9
  antenna_gain_dBi: 3
  shadowing_std_dB: 3
  comm_range_m: 150
  per_snr50_dB: 3
  per_slope_dB: 1.5

compute:
  local_data_Mbit_per_frame: 40
  frames_per_s: 10
  cpu_GHz: [0.8, 1.5]
  cpu_cores: 64
  beta_cycles_per_bit: 100

energy:
  threshold_J: 6
  period_s: 1
  eps_J_per_Mbit: 0.01
  tau_c_s: 1
  tau_t_s: 1

compression:
  ratios: paper
  r_min: 0.3
  r_max: 0.95
  eta: 1
  blur_m: 0.5

utility:
  omega1_per_Mbit_per_s: 0.01
  omega2_per_m2: 0.001

solver:
  priority_gate: 0.1
  eps_P: 0.05
  max_iterations: 10
  max_reinitialisations: 2
  convergence_tol: 1.0e-6
