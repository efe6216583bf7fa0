name: targets
description: A 10 x 8 m room with six 145 mm sphere targets on poles and eight flat targets (discs and squares) on the walls;
  all target centres are control points (total station, 1.5 mm).
sky_open: false
rtk: false
people_per_scan: 0
flags: {}
site: {}
free_areas:
- [0.5, 0.5, 9.5, 7.5]
setups:
- {x: 3.0, y: 3.0, yaw_deg: 20.0}
- {x: 7.0, y: 3.0, yaw_deg: 110.0}
- {x: 7.0, y: 6.0, yaw_deg: 200.0}
- {x: 3.0, y: 6.3, yaw_deg: 290.0}
- {x: 5.0, y: 1.2, tilt_deg: 3.0, tilt_azimuth_deg: 40.0, note: unlevelled (3 deg)}
control_points:
- name: S0
  xyz: [2.0, 2.0, 1.3]
  sigma_m: 0.0015
- name: S1
  xyz: [8.0, 2.0, 1.6]
  sigma_m: 0.0015
- name: S2
  xyz: [5.0, 4.0, 1.9]
  sigma_m: 0.0015
- name: S3
  xyz: [2.0, 5.5, 1.5]
  sigma_m: 0.0015
- name: S4
  xyz: [8.0, 4.5, 1.2]
  sigma_m: 0.0015
- name: S5
  xyz: [5.0, 7.0, 1.7]
  sigma_m: 0.0015
- name: F0
  xyz: [3.0, 7.999, 1.6]
  sigma_m: 0.0015
- name: F1
  xyz: [7.0, 7.999, 2.2]
  sigma_m: 0.0015
- name: F2
  xyz: [0.001, 2.0, 1.8]
  sigma_m: 0.0015
- name: F3
  xyz: [0.001, 6.0, 1.2]
  sigma_m: 0.0015
- name: F4
  xyz: [9.999, 1.5, 1.5]
  sigma_m: 0.0015
- name: F5
  xyz: [9.999, 5.0, 2.0]
  sigma_m: 0.0015
- name: F6
  xyz: [2.0, 0.001, 2.1]
  sigma_m: 0.0015
- name: F7
  xyz: [8.0, 0.001, 1.4]
  sigma_m: 0.0015
primitives:
- {kind: plane, reflectance_db: -13.0, name: floor}
- kind: box
  center: [2.15, -0.1, 1.5]
  size: [4.7, 0.2, 3.0]
  reflectance_db: -7.0
  name: room_s_pier0
- kind: box
  center: [5.0, -0.1, 2.55]
  size: [1.0, 0.2, 0.9]
  reflectance_db: -7.0
  name: room_s_lintel0
- kind: box
  center: [7.85, -0.1, 1.5]
  size: [4.7, 0.2, 3.0]
  reflectance_db: -7.0
  name: room_s_pier_end
- kind: box
  center: [5.0, 8.1, 1.5]
  size: [10.4, 0.2, 3.0]
  reflectance_db: -7.0
  name: room_n_pier_end
- kind: box
  center: [-0.1, 4.0, 1.5]
  size: [8.0, 0.2, 3.0]
  rpy_deg: [0.0, 0.0, 90.0]
  reflectance_db: -7.0
  name: room_w_pier_end
- kind: box
  center: [10.1, 4.0, 1.5]
  size: [8.0, 0.2, 3.0]
  rpy_deg: [0.0, 0.0, 90.0]
  reflectance_db: -7.0
  name: room_e_pier_end
- kind: box
  center: [5.0, 4.0, 3.1]
  size: [10.4, 8.4, 0.2]
  reflectance_db: -6.0
  name: ceiling
- kind: box
  center: [8.5, 6.5, 0.45]
  size: [1.5, 1.0, 0.9]
  reflectance_db: -14.0
  name: table
- kind: box
  center: [1.2, 6.8, 1.0]
  size: [1.4, 0.5, 2.0]
  reflectance_db: -9.0
  name: cabinet
- kind: sphere
  center: [2.0, 2.0, 1.3]
  radius: 0.0725
  reflectance_db: 3.0
  name: sphere0
- kind: cylinder
  center: [2.0, 2.0, 0.0]
  radius: 0.012
  height: 1.2275
  reflectance_db: -10.0
  name: sphere0_pole
- kind: sphere
  center: [8.0, 2.0, 1.6]
  radius: 0.0725
  reflectance_db: 3.0
  name: sphere1
- kind: cylinder
  center: [8.0, 2.0, 0.0]
  radius: 0.012
  height: 1.5275
  reflectance_db: -10.0
  name: sphere1_pole
- kind: sphere
  center: [5.0, 4.0, 1.9]
  radius: 0.0725
  reflectance_db: 3.0
  name: sphere2
- kind: cylinder
  center: [5.0, 4.0, 0.0]
  radius: 0.012
  height: 1.8275
  reflectance_db: -10.0
  name: sphere2_pole
- kind: sphere
  center: [2.0, 5.5, 1.5]
  radius: 0.0725
  reflectance_db: 3.0
  name: sphere3
- kind: cylinder
  center: [2.0, 5.5, 0.0]
  radius: 0.012
  height: 1.4275
  reflectance_db: -10.0
  name: sphere3_pole
- kind: sphere
  center: [8.0, 4.5, 1.2]
  radius: 0.0725
  reflectance_db: 3.0
  name: sphere4
- kind: cylinder
  center: [8.0, 4.5, 0.0]
  radius: 0.012
  height: 1.1275
  reflectance_db: -10.0
  name: sphere4_pole
- kind: sphere
  center: [5.0, 7.0, 1.7]
  radius: 0.0725
  reflectance_db: 3.0
  name: sphere5
- kind: cylinder
  center: [5.0, 7.0, 0.0]
  radius: 0.012
  height: 1.6275
  reflectance_db: -10.0
  name: sphere5_pole
- kind: disc
  center: [3.0, 7.999, 1.6]
  radius: 0.05
  normal: [0.0, -1.0, 0.0]
  reflectance_db: 6.0
  name: flat0
- kind: square
  center: [7.0, 7.999, 2.2]
  radius: 0.075
  normal: [0.0, -1.0, 0.0]
  reflectance_db: 6.0
  name: flat1
- kind: disc
  center: [0.001, 2.0, 1.8]
  radius: 0.05
  normal: [1.0, 0.0, 0.0]
  reflectance_db: 6.0
  name: flat2
- kind: square
  center: [0.001, 6.0, 1.2]
  radius: 0.075
  normal: [1.0, 0.0, 0.0]
  reflectance_db: 6.0
  name: flat3
- kind: disc
  center: [9.999, 1.5, 1.5]
  radius: 0.05
  normal: [-1.0, 0.0, 0.0]
  reflectance_db: 6.0
  name: flat4
- kind: square
  center: [9.999, 5.0, 2.0]
  radius: 0.075
  normal: [-1.0, 0.0, 0.0]
  reflectance_db: 6.0
  name: flat5
- kind: disc
  center: [2.0, 0.001, 2.1]
  radius: 0.05
  normal: [0.0, 1.0, 0.0]
  reflectance_db: 6.0
  name: flat6
- kind: square
  center: [8.0, 0.001, 1.4]
  radius: 0.075
  normal: [0.0, 1.0, 0.0]
  reflectance_db: 6.0
  name: flat7
