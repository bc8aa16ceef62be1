# A codec-coupled scenario: the optimiser's ratios are the codec's (compression.ratios: codec), the
# sender's data is four 960 x 540 cameras at 10 frames/s, and the channel is a 10 MHz V2X sidelink,
# so that a link's capacity per frame interval, C_ij * T, lies inside and around what the codec
# produces for one frame: near links carry high ratios, far or shadowed ones low ones, and some
# carry too little for the floor of (5) and are infeasible. Values marked "choice" are not from a
# standard; the rest cite their source. Units and readings: optimizer/scenario.py, docs/optimizer.md.
name: v2v_sidelink
seed: 1

road:
  length_m: 200                  # the paper's six-lane highway of 200 m
  lanes_per_direction: 3
  lane_width_m: 3.5              # choice (as paper_default)
  shoulder_width_m: 3.0          # choice

traffic:
  vehicles: 8                    # choice
  speed_kmh: [0, 50]             # the paper's speeds (they do not enter the model)
  parked_cars: 3                 # choice
  pedestrians: 4                 # choice
  vehicle_length_m: 4.5
  vehicle_width_m: 1.8
  pedestrian_size_m: 0.6
  min_gap_m: 2.0

sensing:
  range_m: 50                    # choice: the 100 m x 100 m BEV of OPV2V/CoBEVT (as paper_default)
  resolution_m_per_px: 0.5
  noise_std_m: 0.1
  noise_growth_m_per_m: 0.01
  heading_noise_rad: 0.02
  min_visible_fraction: 0.4

cameras:                         # A_i = 4 x 960 x 540 x 24 bit x 10 frames/s = 497.7 Mbit/s
  count: 4                       # the paper's four cameras per vehicle (OPV2V)
  width_px: 960                  # the frames of samples/ and the dash-camera clip they come from
  height_px: 540

channel:
  carrier_GHz: 5.9               # 3GPP TR 37.885 V2X carrier (ITS band)
  bandwidth_MHz: 10              # one 10 MHz ITS channel (ETSI EN 302 571; LTE-V2X and IEEE 802.11p channel width)
  subchannels: 10                # K: sub-channels of 5 PRBs (TS 36.213 V2X sub-channel sizes), about 1 MHz each
  tx_power_mW: 100               # P_t = 20 dBm (TR 37.885 UE power up to 23 dBm; 802.11p class C 20 dBm)
  noise_psd_dBm_per_Hz: -174     # N0
  interference_dB: 8             # the paper's "High" noise level (co-channel V2X traffic)
  noise_figure_dB: 9             # TR 37.885 UE noise figure
  antenna_gain_dBi: 3            # TR 37.885 vehicle antenna, each end
  shadowing_std_dB: 3            # TR 37.885 highway LOS log-normal shadowing
  comm_range_m: 150              # the paper's communication range; normalises L_ij
  per_snr50_dB: 3                # choice (as paper_default)
  per_slope_dB: 1.5              # choice

compute:
  frames_per_s: 10               # T = 0.1 s, the paper's latency budget (OPV2V/CARLA rate)
  cpu_GHz: [1, 3]                # F_j per core, the paper's "1 GHz - 3 GHz"
  cpu_cores: 64                  # choice (as paper_default): F_j/beta = 640-1920 Mbit/s
  beta_cycles_per_bit: 100       # the paper's beta

energy:
  threshold_J: 5.5               # choice: E^T_j per 1 s period; the local data takes 4.98 J of it
  period_s: 1
  eps_J_per_Mbit: 0.01           # choice (as paper_default)
  tau_c_s: 1
  tau_t_s: 1

compression:
  ratios: codec                  # r_min, r_max from the codec's lambda table; (5): r >= eta * r_max * e^-L
  table: v2v_sidelink_lut.json   # measured on the clip's frames at 960 x 540 (pacp lut --scenario v2v_sidelink; pacp rebuild)
  eta: 0.8                       # choice: a near link needs at least 0.8 r_max, one at 150 m 0.29 r_max
  blur_m: 0.5                    # choice (as paper_default): BEV blur std blur_m * (r_max/r - 1)

utility:
  omega1_per_Mbit_per_s: 0.01    # the paper's omega1
  omega2_per_m2: 0.001           # the paper's omega2

solver:
  priority_gate: 0.1
  eps_P: 0.05
  max_iterations: 10
  max_reinitialisations: 2
  convergence_tol: 1.0e-6
