# v2v_sidelink scaled down for the measurement of issue #41 on a shared 2-core machine: one camera of 480 x 270
# per vehicle (the clip at half size, like the bundled samples; A_i = 31.1 Mbit/s) instead of four of 960 x 540,
# and the channel cut to 0.5 MHz (10 sub-channels). With the factorized coder's table the budgets were bound by
# the channel (r 0.027-0.037); with the context coder's table (r_max 0.0311) r lies in 0.027-0.031 and 41 % of
# the frames sit at r_max, the table's top; everything else as v2v_sidelink.yaml.
name: v2v_sidelink_small
seed: 1
road:
  length_m: 200
  lanes_per_direction: 3
  lane_width_m: 3.5
  shoulder_width_m: 3.0
traffic:
  vehicles: 8
  speed_kmh:
  - 0
  - 50
  parked_cars: 3
  pedestrians: 4
  vehicle_length_m: 4.5
  vehicle_width_m: 1.8
  pedestrian_size_m: 0.6
  min_gap_m: 2.0
sensing:
  range_m: 50
  resolution_m_per_px: 0.5
  noise_std_m: 0.1
  noise_growth_m_per_m: 0.01
  heading_noise_rad: 0.02
  min_visible_fraction: 0.4
cameras:
  count: 1
  width_px: 480
  height_px: 270
channel:
  carrier_GHz: 5.9
  bandwidth_MHz: 0.5
  subchannels: 10
  tx_power_mW: 100
  noise_psd_dBm_per_Hz: -174
  interference_dB: 8
  noise_figure_dB: 9
  antenna_gain_dBi: 3
  shadowing_std_dB: 3
  comm_range_m: 150
  per_snr50_dB: 3
  per_slope_dB: 1.5
compute:
  frames_per_s: 10
  cpu_GHz:
  - 1
  - 3
  cpu_cores: 64
  beta_cycles_per_bit: 100
energy:
  threshold_J: 5.5
  period_s: 1
  eps_J_per_Mbit: 0.01
  tau_c_s: 1
  tau_t_s: 1
compression:
  ratios: codec
  table: ../../configs/scenarios/v2v_sidelink_lut.json
  eta: 0.8
  blur_m: 0.5
utility:
  omega1_per_Mbit_per_s: 0.01
  omega2_per_m2: 0.001
solver:
  priority_gate: 0.1
  eps_P: 0.05
  max_iterations: 10
  max_reinitialisations: 2
  convergence_tol: 1.0e-06
