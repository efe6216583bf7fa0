# Parameters for the "urban_outdoor" scene preset (guide Table 2: 0.25 m voxels).
# One file serves every node (/** applies to all) and the offline command:
#   tls-registration run --params config/urban_outdoor.yaml
#   scan_ingest --ros-args --params-file config/urban_outdoor.yaml
# ROS parameter types are strict: write floats with a decimal point (20.0, not 20).
/**:
  ros__parameters:
    scene_preset: urban_outdoor
    voxel_size: 0.25            # m, reduction voxel for registration (Table 2)
    map_voxel_size: 0.5        # m, merged map on /tls/map
    map_move_fraction: 0.1     # /tls/map: a scan is re-placed when the adjustment moves its points by more than this x map_voxel_size
    outputs:                  # the network outputs (io/outputs.py OutputPolicy): changes only between full snapshots
      snapshot_every: 10      # every N-th network update in full (all poses, DELETEALL + all markers, all statuses) with /tls/map and /tls/poses; 1 = every update in full
      pose_tolerance_m: 0.0001      # /tls/scan_poses: a pose goes out when new or moved by more than this (or the rotation below) since it last went out
      pose_tolerance_rad: 0.000005
      sigma_tolerance: 0.05   # ... or when its stationing sigma changed by more than this fraction
      marker_tolerance_m: 0.001     # a marker is re-sent when it moved by more than this or its colour / label changed
      idle_flush_s: 1.0       # block_adjuster: the full snapshot (and the files of output_dir) this long after the last update
    max_points: 60000000      # larger scans get a failed status (split them into chunks)
    filters:                  # guide 3.3; see core/filters/config.py FilterConfig for all settings
      min_range_m: 0.5        # range gate; 1.8 removes a robot carriage (guide Fig. 13)
      reflectance_min_db: -25.0   # careful: dark surfaces reach about -20 dB
      deviation_max: 10.0     # pulse-shape deviation above this = mixed signal
      moving_objects: false   # needs registered neighbours (done in the ICP node when enabled)
    icp:                      # core/icp.py ICPConfig; lengths of the preset scale with the voxel
      preset: urban_outdoor
    network:
      max_neighbours: 3       # register each new scan against this many overlapping scans
      min_shared_fraction: 0.05
      global_search: true     # no usable prior or ICP from it rejected: levelled yaw + translation search
    adjustment:
      datum: levelled         # levelled (first scan position + heading) | first | free | control
      snooping: true          # Baarda data snooping, one blunder at a time
      alpha0: 0.001           # w-test significance (critical value 3.29)
      stationing_limit_mm: 10.0   # required stationing accuracy (display colours, warnings)
      inclinometer_offset: true   # the instrument's tilt offset as 2 unknowns once significant (chi2(2), alpha0)
      inclinometer_offset_sigma_mrad: 1.0   # its prior: zero within the calibration bound
    targets:                  # retro-reflective targets of each scan (core/targets.py), on /tls/targets
      enabled: true
      min_reflectance_db: 0.0     # retro-reflectors > 0 dB (guide 3.3); natural surfaces stay below
      min_points: 5
      max_rms_m: 0.005            # plane / sphere fit RMS above this: not the modelled shape
      sphere_radii_m: [0.0725]    # known sphere targets (145 mm); a fitted radius must be within 15 mm
    control_points:           # core/control_points.py; `process/run --control-points CSV` sets file
      file: ''                # CSV name,x,y,z[,sigma][,role] (m); '' = no control points
      role: check             # check: check points after a rigid fit project -> control; control: the datum of the adjustment (coordinates in site.crs, ENU project frame; core/control_datum.py)
      match_gate_m: 0.1       # a target matches the nearest control point within this distance
