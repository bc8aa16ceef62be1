# The PACP paper's default scenario (Sec. VI-B and its "Simulation Parameters" table),
# with every unit in its key. The table is not consistent as printed (F_j/β = 10-30 Mbit/s
# is below A_j = 40 Mbit/s). Every printed number is kept; the two multipliers the table
# leaves out are supplied: A_j = 40 Mbit per *frame* at 10 frames/s (400 Mbit/s) and
# F_j = 1-3 GHz per core on 64 cores (F_j/β = 640-1920 Mbit/s). Energies are per 1 s
# period, so E^T_j in J is a power in W. Full reasoning: optimizer/scenario.py and
# docs/optimizer.md. Values marked "choice" are not in the paper.
name: paper_default
seed: 1                          # base seed; `--sweep` uses seed, seed+1, ...

road:
  length_m: 200                  # "six-lane highway of 200 meters"
  lanes_per_direction: 3         # "three lanes allocated for each traveling direction"
  lane_width_m: 3.5              # choice
  shoulder_width_m: 3.0          # choice: parked cars and pedestrians stand here

traffic:
  vehicles: 10                   # N
  speed_kmh: [0, 50]             # "ranging from 0 to 50 km/h"
  parked_cars: 3                 # choice (the system-model figure has a parked car)
  pedestrians: 4                 # choice (... and a pedestrian in its blind spot)
  vehicle_length_m: 4.5          # choice
  vehicle_width_m: 1.8           # choice
  pedestrian_size_m: 0.6         # choice
  min_gap_m: 2.0                 # choice

sensing:
  range_m: 50                    # choice: the 100 m x 100 m BEV of OPV2V/CoBEVT
  resolution_m_per_px: 0.5       # BEV and coverage raster
  noise_std_m: 0.1               # choice: position noise at 0 m ...
  noise_growth_m_per_m: 0.01     # ... growing by 1 cm per metre
  heading_noise_rad: 0.02        # choice
  min_visible_fraction: 0.4      # an object is perceived if >= 2 of its 5 sample points are seen

channel:
  carrier_GHz: 5.9               # 3GPP TR 37.885 V2X carrier
  bandwidth_MHz: 200             # W
  subchannels: 4                 # K
  tx_power_mW: 8                 # P_t
  noise_psd_dBm_per_Hz: -174     # N0
  interference_dB: 0             # noise experiment: 0 / 4 / 8 dB above -174 dBm/Hz
  noise_figure_dB: 9             # TR 37.885 UE noise figure
  antenna_gain_dBi: 3            # TR 37.885 vehicle antenna, each end
  shadowing_std_dB: 3            # TR 37.885 highway LOS log-normal shadowing
  comm_range_m: 150              # "the communication range for vehicles is 150 m"
  per_snr50_dB: 3                # choice: link quality, half the frames lost at 3 dB SNR
  per_slope_dB: 1.5              # choice

compute:
  local_data_Mbit_per_frame: 40  # A_j, "40 Mbits": one frame of four 800x600 RGB cameras
  frames_per_s: 10               # choice (OPV2V/CARLA rate): A_j = 400 Mbit/s
  cpu_GHz: [1, 3]                # F_j per core, "1 GHz - 3 GHz"
  cpu_cores: 64                  # choice: F_j/beta = 640-1920 Mbit/s
  beta_cycles_per_bit: 100       # β as printed

energy:
  threshold_J: 1000              # E^T_j per 1 s period: the table's "1 kW"
  period_s: 1
  eps_J_per_Mbit: 0.01           # ε_j, choice (10 nJ/bit)
  tau_c_s: 1                     # τ^c_j, choice
  tau_t_s: 1                     # τ^t_j, choice

compression:
  ratios: paper                  # the paper's reading: r_min, r_max as printed, (5) r e^L >= eta
  r_min: 0.3                     # "(0.3, 0.95)"
  r_max: 0.95
  eta: 1                         # η
  blur_m: 0.5                    # choice: BEV blur std after the codec, blur_m·(r_max/r - 1)

utility:
  omega1_per_Mbit_per_s: 0.01    # ω1
  omega2_per_m2: 0.001           # ω2

solver:
  priority_gate: 0.1             # choice: the gate on P_ij
  eps_P: 0.05                    # choice: ε_P of Algorithm 2
  max_iterations: 10
  max_reinitialisations: 2
  convergence_tol: 1.0e-6
