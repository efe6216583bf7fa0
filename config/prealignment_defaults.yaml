# Defaults of tls_registration.core.prealignment.PrealignmentConfig (PrealignmentConfig.from_yaml).
# Units: SI unless the name says otherwise. The noise model matches a scanner-grade MEMS IMU and the
# guide's Table 1 (inclinometer ~0.01 deg, compass several deg, RTK cm, GNSS m, barometer ~1 m).
prealignment:
  # --- IMU ---
  gyro_arw_deg_sqrt_h: 0.15          # angle random walk
  gyro_bias_sigma_deg_s: 0.1         # turn-on bias before the first still window estimates it
  gyro_bias_rw_deg_h_sqrt_h: 10.0    # rate random walk
  gyro_scale_sigma: 0.001            # scale factor (estimated as a state)
  accel_vrw_m_s_sqrt_h: 0.06         # velocity random walk (100 ug/sqrt(Hz))
  accel_bias_sigma_m_s2: 0.025       # turn-on bias of a MEMS IMU (2.5 mg; up to 5 mg seen, issue 23)
  accel_bias_rw_m_s2_sqrt_s: 2.0e-5
  earth_rate: true                   # compensate the earth rotation (needs the site latitude)
  static_accel_floor_m_s2: 1.0e-4    # floor of a still-window mean (vibration, model)
  static_gyro_floor_rad_s: 2.0e-6
  zupt_sigma_m_s: 1.0e-4             # zero-velocity update while still
  carry_accel_floor_m_s2: 1.0e-4     # relative prior floor: position >= b t^2, tilt >= b/g over a carry of t s
  carry_gyro_floor_deg_s: 2.0e-4     # ... heading >= b_g t
  innovation_gate_prob: 0.999        # arrival tests (zero velocity, specific force) failing: carry inflated
  # --- stillness detection (0.5 s moving averages) ---
  still_gyro_rad_s: 0.005
  still_accel_m_s2: 0.03
  still_margin_s: 3.0                # integrated before / after the detected motion
  still_min_s: 1.0                   # shortest still window used for levelling
  imu_max_gap_s: 0.5                 # longer IMU gaps during a carry: motion unknown
  reorder_window_s: 1.0              # late samples up to this much older than the newest are put in order
  # --- without IMU ---
  tilt_prior_sigma_deg: 10.0         # tripod levelled by eye: not 'determined'
  unknown_position_sigma_m: 100.0    # carry without IMU: position unknown
  unknown_yaw_sigma_deg: 104.0       # uniform heading
  # --- compass ---
  compass_heading_sigma_deg: 2.0     # residual hard/soft iron after calibration (Table 1: several deg)
  compass_unverified_sigma_deg: 12.0 # a compass nothing checks (heading unknown): steel the gates let through
  mag_magnitude_gate_T: 2.0e-6       # |B| vs SiteReference.mag_total_T
  mag_dip_gate_deg: 1.5              # dip vs SiteReference.mag_dip_deg (when levelled)
  mag_gate_prob: 0.999               # innovation gate (chi-square, 2 dof)
  # --- GNSS ---
  gnss_min_status: 0                 # NavSatStatus: -1 no fix (ignored), 0 fix, 1 SBAS, 2 GBAS (RTK)
  gnss_default_sigma_m: [3.0, 3.0, 6.0]  # fixes without covariance
  gnss_gate_prob: 0.999
  gnss_heading_gate_deg: 3.0         # horizontal GNSS needs the project heading (compass) to this
  # --- barometer ---
  baro_floor_m: 0.05
  baro_drift_m_sqrt_h: 1.0           # weather drift random walk
  # --- output ---
  determined_sigma_m: 5.0            # sigma below this: component determined
  determined_sigma_deg: 10.0
  undetermined_var_m2: 1.0e+6        # variance written for undetermined components
  undetermined_var_rad2: 9.869604401089358  # pi^2
  max_buffer_s: 7200.0               # sensor history kept for re-processing after late registrations
  # --- project frame ---
  # first_scan: the levelled first scan (origin, heading); enu: the local east-north-up frame of the site
  # reference (params section 'site': lat_deg, lon_deg, h_m, ...), first scan at its GNSS position with its
  # compass heading; auto: enu when a site reference is given and the first scan has a usable GNSS fix
  project_frame: first_scan
  # --- feedback of the registered poses ---
  # false: a registered (adjusted) pose is a measurement less the information of the scan's own
  # inclination (the prior's roll and pitch, already in the filter); true: the whole adjusted pose
  registered_tilt_feedback: false
  registered_reset_prob: 0.9999      # a registered pose this far off (chi-square of position + heading) resets the pose
