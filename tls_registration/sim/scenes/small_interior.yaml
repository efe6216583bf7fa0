name: small_interior
description: rooms in a row with a dead-end side room
sky_open: false
rtk: false
people_per_scan: 1
flags: {dead_end: true, anchor_return: true}
site: {}
free_areas:
- [0.3, 0.3, 4.085711, 4.7]
- [4.835711, 0.3, 9.733544, 4.7]
- [10.483544, 0.3, 15.688039, 4.7]
- [16.438039, 0.3, 19.924106, 4.7]
setups:
- {x: 2.1928553041537993, y: 2.5, yaw_deg: 30.0}
- {x: 4.460710608307599, y: 1.5, yaw_deg: 120.0, note: doorway 0-1}
- {x: 7.2846274019677715, y: 2.5, yaw_deg: 250.0}
- {x: 6.035710608307599, y: 5.075, yaw_deg: 10.0, note: side door}
- {x: 6.535710608307599, y: 7.15, yaw_deg: 200.0, note: dead end}
- {x: 6.335710608307599, y: 4.0, yaw_deg: 300.0, note: 'anchor: back at a known position'}
- {x: 10.108544195627942, y: 3.5, yaw_deg: 60.0, note: doorway 1-2}
- {x: 13.085791732062981, y: 2.5, yaw_deg: 220.0}
- {x: 16.063039268498017, y: 1.5, yaw_deg: 120.0, note: doorway 2-3}
- {x: 18.18107278105594, y: 2.5, yaw_deg: 290.0}
control_points: []
primitives:
- {kind: plane, reflectance_db: -13.0, name: floor}
- kind: box
  center: [1.050169, -0.075, 1.4]
  size: [2.400337, 0.15, 2.8]
  reflectance_db: -8.408295661690175
  name: r0_s_pier0
- kind: box
  center: [2.850337, -0.075, 0.45]
  size: [1.2, 0.15, 0.9]
  reflectance_db: -8.408295661690175
  name: r0_s_sill0
- kind: box
  center: [2.850337, -0.075, 2.45]
  size: [1.2, 0.15, 0.7]
  reflectance_db: -8.408295661690175
  name: r0_s_lintel0
- kind: box
  center: [3.993024, -0.075, 1.4]
  size: [1.085373, 0.15, 2.8]
  reflectance_db: -8.408295661690175
  name: r0_s_pier_end
- kind: box
  center: [2.192855, 5.075, 1.4]
  size: [4.685711, 0.15, 2.8]
  reflectance_db: -8.408295661690175
  name: r0_n_pier_end
- kind: box
  center: [-0.075, 2.5, 1.4]
  size: [5.0, 0.15, 2.8]
  rpy_deg: [0.0, 0.0, 90.0]
  reflectance_db: -8.408295661690175
  name: r0_w_pier_end
- kind: box
  center: [4.460711, 0.5, 1.4]
  size: [1.0, 0.15, 2.8]
  rpy_deg: [0.0, 0.0, 90.0]
  reflectance_db: -8.408295661690175
  name: r0_e_pier0
- kind: box
  center: [4.460711, 1.5, 2.45]
  size: [1.0, 0.15, 0.7]
  rpy_deg: [0.0, 0.0, 90.0]
  reflectance_db: -8.408295661690175
  name: r0_e_lintel0
- kind: box
  center: [4.460711, 3.5, 1.4]
  size: [3.0, 0.15, 2.8]
  rpy_deg: [0.0, 0.0, 90.0]
  reflectance_db: -8.408295661690175
  name: r0_e_pier_end
- kind: box
  center: [2.192855, 2.5, 2.9]
  size: [4.685711, 5.3, 0.2]
  reflectance_db: -6.0
  name: r0_ceiling
- kind: box
  center: [2.35901, 4.423655, 0.225]
  size: [1.117335, 0.890042, 0.45]
  rpy_deg: [0.0, 0.0, -17.729432]
  reflectance_db: -11.694044557021583
  name: r0_furn0
- kind: box
  center: [1.296662, 3.708811, 0.95]
  size: [1.077075, 0.611965, 1.9]
  rpy_deg: [0.0, 0.0, 22.040013]
  reflectance_db: -18.068604931582236
  name: r0_furn1
- kind: box
  center: [0.78141, 4.083777, 0.45]
  size: [1.053902, 0.566287, 0.9]
  rpy_deg: [0.0, 0.0, -4.203078]
  reflectance_db: -17.78463050056859
  name: r0_furn2
- kind: box
  center: [6.061881, -0.075, 1.4]
  size: [3.35234, 0.15, 2.8]
  reflectance_db: -8.191135888847848
  name: r1_s_pier0
- kind: box
  center: [8.338051, -0.075, 0.45]
  size: [1.2, 0.15, 0.9]
  reflectance_db: -8.191135888847848
  name: r1_s_sill0
- kind: box
  center: [8.338051, -0.075, 2.45]
  size: [1.2, 0.15, 0.7]
  reflectance_db: -8.191135888847848
  name: r1_s_lintel0
- kind: box
  center: [9.560798, -0.075, 1.4]
  size: [1.245493, 0.15, 2.8]
  reflectance_db: -8.191135888847848
  name: r1_s_pier_end
- kind: box
  center: [10.108544, 1.5, 1.4]
  size: [3.0, 0.15, 2.8]
  rpy_deg: [0.0, 0.0, 90.0]
  reflectance_db: -8.191135888847848
  name: r1_e_pier0
- kind: box
  center: [10.108544, 3.5, 2.45]
  size: [1.0, 0.15, 0.7]
  rpy_deg: [0.0, 0.0, 90.0]
  reflectance_db: -8.191135888847848
  name: r1_e_lintel0
- kind: box
  center: [10.108544, 4.5, 1.4]
  size: [1.0, 0.15, 2.8]
  rpy_deg: [0.0, 0.0, 90.0]
  reflectance_db: -8.191135888847848
  name: r1_e_pier_end
- kind: box
  center: [7.284627, 2.5, 2.9]
  size: [5.797834, 5.3, 0.2]
  reflectance_db: -6.0
  name: r1_ceiling
- kind: box
  center: [7.144781, 4.124537, 0.225]
  size: [0.681077, 0.607449, 0.45]
  rpy_deg: [0.0, 0.0, 11.841665]
  reflectance_db: -14.91019008886332
  name: r1_furn0
- kind: box
  center: [8.840384, 2.851528, 0.95]
  size: [0.476535, 0.42043, 1.9]
  rpy_deg: [0.0, 0.0, -11.477415]
  reflectance_db: -15.23935042577994
  name: r1_furn1
- kind: box
  center: [8.809955, 2.365213, 0.45]
  size: [0.524932, 0.503602, 0.9]
  rpy_deg: [0.0, 0.0, -22.367825]
  reflectance_db: -8.911296889494619
  name: r1_furn2
- kind: cylinder
  center: [5.226602, 4.7, 0.0]
  radius: 0.2
  height: 2.8
  name: r1_column
- kind: box
  center: [11.838558, -0.075, 1.4]
  size: [3.610027, 0.15, 2.8]
  reflectance_db: -6.6064315707038475
  name: r2_s_pier0
- kind: box
  center: [14.243571, -0.075, 0.45]
  size: [1.2, 0.15, 0.9]
  reflectance_db: -6.6064315707038475
  name: r2_s_sill0
- kind: box
  center: [14.243571, -0.075, 2.45]
  size: [1.2, 0.15, 0.7]
  reflectance_db: -6.6064315707038475
  name: r2_s_lintel0
- kind: box
  center: [15.490805, -0.075, 1.4]
  size: [1.294468, 0.15, 2.8]
  reflectance_db: -6.6064315707038475
  name: r2_s_pier_end
- kind: box
  center: [13.085792, 5.075, 1.4]
  size: [6.104495, 0.15, 2.8]
  reflectance_db: -6.6064315707038475
  name: r2_n_pier_end
- kind: box
  center: [16.063039, 0.5, 1.4]
  size: [1.0, 0.15, 2.8]
  rpy_deg: [0.0, 0.0, 90.0]
  reflectance_db: -6.6064315707038475
  name: r2_e_pier0
- kind: box
  center: [16.063039, 1.5, 2.45]
  size: [1.0, 0.15, 0.7]
  rpy_deg: [0.0, 0.0, 90.0]
  reflectance_db: -6.6064315707038475
  name: r2_e_lintel0
- kind: box
  center: [16.063039, 3.5, 1.4]
  size: [3.0, 0.15, 2.8]
  rpy_deg: [0.0, 0.0, 90.0]
  reflectance_db: -6.6064315707038475
  name: r2_e_pier_end
- kind: box
  center: [13.085792, 2.5, 2.9]
  size: [6.104495, 5.3, 0.2]
  reflectance_db: -6.0
  name: r2_ceiling
- kind: box
  center: [10.769843, 1.6719, 0.6]
  size: [1.52719, 0.514102, 1.2]
  rpy_deg: [0.0, 0.0, 13.626705]
  reflectance_db: -12.602315734878246
  name: r2_furn0
- kind: box
  center: [11.007554, 2.11615, 0.375]
  size: [1.445112, 0.424008, 0.75]
  rpy_deg: [0.0, 0.0, -15.294357]
  reflectance_db: -7.3216252744815975
  name: r2_furn1
- kind: box
  center: [18.181073, -0.075, 1.4]
  size: [4.386067, 0.15, 2.8]
  reflectance_db: -6.816824069908173
  name: r3_s_pier_end
- kind: box
  center: [18.181073, 5.075, 1.4]
  size: [4.386067, 0.15, 2.8]
  reflectance_db: -6.816824069908173
  name: r3_n_pier_end
- kind: box
  center: [20.299106, 2.5, 1.4]
  size: [5.0, 0.15, 2.8]
  rpy_deg: [0.0, 0.0, 90.0]
  reflectance_db: -6.816824069908173
  name: r3_e_pier_end
- kind: box
  center: [18.181073, 2.5, 2.9]
  size: [4.386067, 5.3, 0.2]
  reflectance_db: -6.0
  name: r3_ceiling
- kind: box
  center: [18.981068, 0.641633, 0.6]
  size: [1.020383, 0.871771, 1.2]
  rpy_deg: [0.0, 0.0, -8.435275]
  reflectance_db: -17.554147513677066
  name: r3_furn0
- kind: box
  center: [17.352968, 0.654556, 0.6]
  size: [0.510138, 0.766588, 1.2]
  rpy_deg: [0.0, 0.0, -23.08575]
  reflectance_db: -11.671060660696684
  name: r3_furn1
- kind: box
  center: [17.724539, 1.022636, 0.45]
  size: [1.291773, 0.59488, 0.9]
  rpy_deg: [0.0, 0.0, -11.087383]
  reflectance_db: -14.070976606192708
  name: r3_furn2
- kind: box
  center: [16.844037, 3.725606, 0.45]
  size: [1.74875, 0.944353, 0.9]
  rpy_deg: [0.0, 0.0, 11.002484]
  reflectance_db: -17.841046411236075
  name: r3_furn3
- kind: box
  center: [4.985711, 5.075, 1.4]
  size: [1.2, 0.15, 2.8]
  reflectance_db: -7.0
  name: r1_n_pier0
- kind: box
  center: [6.035711, 5.075, 2.45]
  size: [0.9, 0.15, 0.7]
  reflectance_db: -7.0
  name: r1_n_lintel0
- kind: box
  center: [8.334627, 5.075, 1.4]
  size: [3.697834, 0.15, 2.8]
  reflectance_db: -7.0
  name: r1_n_pier_end
- kind: box
  center: [6.785711, 8.725, 1.4]
  size: [3.8, 0.15, 2.8]
  name: side_n_pier_end
- kind: box
  center: [4.960711, 6.9, 1.4]
  size: [3.5, 0.15, 2.8]
  rpy_deg: [0.0, 0.0, 90.0]
  name: side_w_pier_end
- kind: box
  center: [8.610711, 6.9, 1.4]
  size: [3.5, 0.15, 2.8]
  rpy_deg: [0.0, 0.0, 90.0]
  name: side_e_pier_end
- kind: box
  center: [6.785711, 6.975, 2.9]
  size: [3.8, 3.65, 0.2]
  reflectance_db: -6.0
  name: side_ceiling
- kind: box
  center: [7.535711, 8.15, 0.45]
  size: [1.2, 0.6, 0.9]
  reflectance_db: -15.0
  name: side_crate
