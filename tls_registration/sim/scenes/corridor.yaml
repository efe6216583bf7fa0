name: corridor
description: featureless 60 m corridor
sky_open: false
rtk: false
people_per_scan: 0
flags: {degenerate_axis: x}
site: {}
free_areas:
- [0.5, 0.4, 59.5, 1.6]
setups:
- {x: 2.0, y: 1.0}
- {x: 9.0, y: 1.0, yaw_deg: 53.0}
- {x: 16.0, y: 1.0, yaw_deg: 106.0}
- {x: 23.0, y: 1.0, yaw_deg: 159.0}
- {x: 30.0, y: 1.0, yaw_deg: 212.0}
- {x: 37.0, y: 1.0, yaw_deg: 265.0}
- {x: 44.0, y: 1.0, yaw_deg: 318.0}
- {x: 51.0, y: 1.0, yaw_deg: 11.0}
- {x: 58.0, y: 1.0, yaw_deg: 64.0}
control_points: []
primitives:
- {kind: plane, reflectance_db: -13.0, name: floor}
- kind: box
  center: [30.0, -0.1, 1.3]
  size: [60.4, 0.2, 2.6]
  reflectance_db: -6.0
  name: corr_s_pier_end
- kind: box
  center: [30.0, 2.1, 1.3]
  size: [60.4, 0.2, 2.6]
  reflectance_db: -6.0
  name: corr_n_pier_end
- kind: box
  center: [-0.1, 1.0, 1.3]
  size: [2.0, 0.2, 2.6]
  rpy_deg: [0.0, 0.0, 90.0]
  reflectance_db: -6.0
  name: corr_w_pier_end
- kind: box
  center: [60.1, 1.0, 1.3]
  size: [2.0, 0.2, 2.6]
  rpy_deg: [0.0, 0.0, 90.0]
  reflectance_db: -6.0
  name: corr_e_pier_end
- kind: box
  center: [30.0, 1.0, 2.7]
  size: [60.4, 2.4, 0.2]
  reflectance_db: -6.0
  name: ceiling
