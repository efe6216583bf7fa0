name: two_rooms
description: 'Demo scene, following best practice (guide 7.2): a small building with two rooms (6 x 5 m and 5 x 4 m, ceiling
  2.8 m) joined by a doorway, an entrance in the west and an exit in the east, in a yard with trees, poles, a car and garden
  walls. 10 setups: start outdoors (GNSS), the entrance doorway, room A, the A-B doorway, room B (one setup 0.9 m from a steel
  shelf), the exit doorway, outdoors east and south. Four flat retro-reflective targets are control points.'
sky_open: false
rtk: false
people_per_scan: 1
flags: {}
site: {}
free_areas:
- [0.4, 0.4, 5.6, 4.6]
- [6.5, 0.4, 10.8, 3.6]
- [-10.0, -8.0, 19.0, -1.5]
- [-10.0, 6.0, 19.0, 12.0]
setups:
- {x: -3.0, y: 2.5, yaw_deg: 15.0, sky_open: true, rtk: true, note: 'outdoors, entrance side (GNSS)'}
- {x: -0.15, y: 2.5, yaw_deg: 100.0, note: entrance doorway}
- {x: 1.8, y: 2.0, yaw_deg: 200.0}
- {x: 4.2, y: 3.0, yaw_deg: 310.0}
- {x: 6.075, y: 2.0, yaw_deg: 45.0, note: doorway A-B}
- {x: 8.0, y: 2.4, yaw_deg: 170.0}
- {x: 9.6, y: 2.6, yaw_deg: 260.0, note: 0.9 m from steel shelf}
- {x: 11.3, y: 2.0, yaw_deg: 330.0, note: exit doorway}
- {x: 14.0, y: 2.0, yaw_deg: 80.0, sky_open: true, rtk: true, note: outdoors east}
- {x: 13.5, y: -2.0, yaw_deg: 140.0, sky_open: true, rtk: true, note: outdoors south-east corner}
control_points:
- name: T1
  xyz: [2.9, 4.999, 1.6]
  sigma_m: 0.002
- name: T2
  xyz: [0.001, 1.0, 1.7]
  sigma_m: 0.002
- name: T3
  xyz: [8.8, 0.001, 1.5]
  sigma_m: 0.002
- name: T4
  xyz: [11.149, 3.2, 1.6]
  sigma_m: 0.002
primitives:
- {kind: plane, reflectance_db: -12.0, name: ground}
- kind: box
  center: [0.6, -0.15, 1.5]
  size: [1.8, 0.3, 3.0]
  reflectance_db: -7.0
  name: south_pier0
- kind: box
  center: [2.25, -0.15, 0.45]
  size: [1.5, 0.3, 0.9]
  reflectance_db: -7.0
  name: south_sill0
- kind: box
  center: [2.25, -0.15, 2.55]
  size: [1.5, 0.3, 0.9]
  reflectance_db: -7.0
  name: south_lintel0
- kind: box
  center: [5.5, -0.15, 1.5]
  size: [5.0, 0.3, 3.0]
  reflectance_db: -7.0
  name: south_pier1
- kind: box
  center: [8.75, -0.15, 0.45]
  size: [1.5, 0.3, 0.9]
  reflectance_db: -7.0
  name: south_sill1
- kind: box
  center: [8.75, -0.15, 2.55]
  size: [1.5, 0.3, 0.9]
  reflectance_db: -7.0
  name: south_lintel1
- kind: box
  center: [10.475, -0.15, 1.5]
  size: [1.95, 0.3, 3.0]
  reflectance_db: -7.0
  name: south_pier_end
- kind: box
  center: [1.35, 5.15, 1.5]
  size: [3.3, 0.3, 3.0]
  reflectance_db: -7.0
  name: northA_pier0
- kind: box
  center: [3.6, 5.15, 0.45]
  size: [1.2, 0.3, 0.9]
  reflectance_db: -7.0
  name: northA_sill0
- kind: box
  center: [3.6, 5.15, 2.55]
  size: [1.2, 0.3, 0.9]
  reflectance_db: -7.0
  name: northA_lintel0
- kind: box
  center: [5.175, 5.15, 1.5]
  size: [1.95, 0.3, 3.0]
  reflectance_db: -7.0
  name: northA_pier_end
- kind: box
  center: [8.725, 4.15, 1.5]
  size: [5.45, 0.3, 3.0]
  reflectance_db: -7.0
  name: northB_pier_end
- kind: box
  center: [-0.15, 1.0, 1.5]
  size: [2.0, 0.3, 3.0]
  rpy_deg: [0.0, 0.0, 90.0]
  reflectance_db: -7.0
  name: west_pier0
- kind: box
  center: [-0.15, 2.5, 2.55]
  size: [1.0, 0.3, 0.9]
  rpy_deg: [0.0, 0.0, 90.0]
  reflectance_db: -7.0
  name: west_lintel0
- kind: box
  center: [-0.15, 4.0, 1.5]
  size: [2.0, 0.3, 3.0]
  rpy_deg: [0.0, 0.0, 90.0]
  reflectance_db: -7.0
  name: west_pier_end
- kind: box
  center: [11.3, 0.75, 1.5]
  size: [1.5, 0.3, 3.0]
  rpy_deg: [0.0, 0.0, 90.0]
  reflectance_db: -7.0
  name: east_pier0
- kind: box
  center: [11.3, 2.0, 2.55]
  size: [1.0, 0.3, 0.9]
  rpy_deg: [0.0, 0.0, 90.0]
  reflectance_db: -7.0
  name: east_lintel0
- kind: box
  center: [11.3, 3.25, 1.5]
  size: [1.5, 0.3, 3.0]
  rpy_deg: [0.0, 0.0, 90.0]
  reflectance_db: -7.0
  name: east_pier_end
- kind: box
  center: [6.075, 0.75, 1.4]
  size: [1.5, 0.15, 2.8]
  rpy_deg: [0.0, 0.0, 90.0]
  reflectance_db: -6.0
  name: partition_pier0
- kind: box
  center: [6.075, 2.0, 2.45]
  size: [1.0, 0.15, 0.7]
  rpy_deg: [0.0, 0.0, 90.0]
  reflectance_db: -6.0
  name: partition_lintel0
- kind: box
  center: [6.075, 3.75, 1.4]
  size: [2.5, 0.15, 2.8]
  rpy_deg: [0.0, 0.0, 90.0]
  reflectance_db: -6.0
  name: partition_pier_end
- kind: box
  center: [2.925, 2.5, 2.9]
  size: [6.45, 5.6, 0.2]
  reflectance_db: -6.0
  name: ceilingA
- kind: box
  center: [8.725, 2.0, 2.9]
  size: [5.45, 4.6, 0.2]
  reflectance_db: -6.0
  name: ceilingB
- kind: box
  center: [2.2, 3.9, 0.375]
  size: [1.6, 0.8, 0.75]
  reflectance_db: -14.0
  name: tableA
- kind: box
  center: [4.8, 4.7, 1.0]
  size: [1.2, 0.5, 2.0]
  reflectance_db: -9.0
  name: cabinetA
- kind: box
  center: [1.2, 0.6, 0.4]
  size: [2.0, 0.9, 0.8]
  reflectance_db: -20.0
  name: sofaA
- kind: box
  center: [5.3, 1.0, 0.45]
  size: [0.6, 0.6, 0.9]
  rpy_deg: [0.0, 0.0, 15.0]
  reflectance_db: -16.0
  name: boxA
- kind: box
  center: [8.0, 0.8, 0.375]
  size: [1.4, 0.7, 0.75]
  rpy_deg: [0.0, 0.0, 20.0]
  reflectance_db: -13.0
  name: deskB
- kind: box
  center: [9.5, 3.7, 0.9]
  size: [1.0, 0.4, 1.8]
  reflectance_db: -10.0
  steel: true
  name: steel_shelfB
- kind: box
  center: [10.6, 0.5, 0.25]
  size: [0.6, 0.6, 0.5]
  reflectance_db: -20.0
  name: dark_boxB
- kind: cylinder
  center: [7.2, 3.3, 0.0]
  radius: 0.25
  height: 1.1
  reflectance_db: -15.0
  name: binB
- kind: cylinder
  center: [-6.0, 6.0, 0.0]
  radius: 0.3
  height: 5.0
  reflectance_db: -11.0
  name: tree1
- kind: cylinder
  center: [-8.0, -3.0, 0.0]
  radius: 0.25
  height: 4.0
  reflectance_db: -11.0
  name: tree2
- kind: cylinder
  center: [15.0, 7.0, 0.0]
  radius: 0.35
  height: 6.0
  reflectance_db: -11.0
  name: tree3
- kind: cylinder
  center: [16.0, -3.0, 0.0]
  radius: 0.2
  height: 4.0
  reflectance_db: -11.0
  name: tree4
- kind: cylinder
  center: [-3.0, -4.0, 0.0]
  radius: 0.06
  height: 3.5
  reflectance_db: -5.0
  steel: true
  name: lamp1
- kind: cylinder
  center: [13.0, -4.0, 0.0]
  radius: 0.06
  height: 3.5
  reflectance_db: -5.0
  steel: true
  name: lamp2
- kind: box
  center: [-5.0, 10.0, 0.75]
  size: [4.5, 1.8, 1.5]
  rpy_deg: [0.0, 0.0, 10.0]
  reflectance_db: -18.0
  steel: true
  name: car
- kind: box
  center: [5.0, -9.0, 0.6]
  size: [32.0, 0.3, 1.2]
  reflectance_db: -9.0
  name: garden_wall_s
- kind: box
  center: [5.0, 13.0, 1.25]
  size: [32.0, 0.3, 2.5]
  reflectance_db: -9.0
  name: fence_n
- kind: box
  center: [-11.0, 2.0, 1.25]
  size: [0.3, 22.0, 2.5]
  reflectance_db: -9.0
  name: fence_w
- kind: box
  center: [20.0, 6.0, 1.2]
  size: [3.0, 4.0, 2.4]
  reflectance_db: -10.0
  name: shed
- kind: disc
  center: [2.9, 4.999, 1.6]
  radius: 0.05
  normal: [0.0, -1.0, 0.0]
  reflectance_db: 6.0
  name: target_T1
- kind: disc
  center: [0.001, 1.0, 1.7]
  radius: 0.05
  normal: [1.0, 0.0, 0.0]
  reflectance_db: 6.0
  name: target_T2
- kind: disc
  center: [8.8, 0.001, 1.5]
  radius: 0.05
  normal: [0.0, 1.0, 0.0]
  reflectance_db: 6.0
  name: target_T3
- kind: disc
  center: [11.149, 3.2, 1.6]
  radius: 0.05
  normal: [-1.0, 0.0, 0.0]
  reflectance_db: 6.0
  name: target_T4
