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
  center: [2.333074, 4.169492, 0.225]
  size: [1.117335, 0.890042, 0.45]
  rpy_deg: [0.0, 0.0, -17.729432]
  reflectance_db: -11.694044557021583
  name: r0_furn0
- kind: box
  center: [1.309503, 0.754955, 0.45]
  size: [0.683102, 0.940859, 0.9]
  rpy_deg: [0.0, 0.0, -17.953863]
  reflectance_db: -14.813781893665407
  name: r0_furn1
- kind: box
  center: [1.731843, 0.817075, 0.6]
  size: [1.056471, 0.943681, 1.2]
  rpy_deg: [0.0, 0.0, -20.410578]
  reflectance_db: -5.053461866904943
  name: r0_furn2
- kind: box
  center: [4.792653, -0.075, 1.4]
  size: [0.813886, 0.15, 2.8]
  reflectance_db: -6.235840334724963
  name: r1_s_pier0
- kind: box
  center: [5.799596, -0.075, 0.45]
  size: [1.2, 0.15, 0.9]
  reflectance_db: -6.235840334724963
  name: r1_s_sill0
- kind: box
  center: [5.799596, -0.075, 2.45]
  size: [1.2, 0.15, 0.7]
  reflectance_db: -6.235840334724963
  name: r1_s_lintel0
- kind: box
  center: [8.29157, -0.075, 1.4]
  size: [3.783948, 0.15, 2.8]
  reflectance_db: -6.235840334724963
  name: r1_s_pier_end
- kind: box
  center: [10.108544, 1.5, 1.4]
  size: [3.0, 0.15, 2.8]
  rpy_deg: [0.0, 0.0, 90.0]
  reflectance_db: -6.235840334724963
  name: r1_e_pier0
- kind: box
  center: [10.108544, 3.5, 2.45]
  size: [1.0, 0.15, 0.7]
  rpy_deg: [0.0, 0.0, 90.0]
  reflectance_db: -6.235840334724963
  name: r1_e_lintel0
- kind: box
  center: [10.108544, 4.5, 1.4]
  size: [1.0, 0.15, 2.8]
  rpy_deg: [0.0, 0.0, 90.0]
  reflectance_db: -6.235840334724963
  name: r1_e_pier_end
- kind: box
  center: [7.284627, 2.5, 2.9]
  size: [5.797834, 5.3, 0.2]
  reflectance_db: -6.0
  name: r1_ceiling
- kind: box
  center: [8.856042, 2.360633, 0.375]
  size: [0.641737, 0.414752, 0.75]
  rpy_deg: [0.0, 0.0, -22.367825]
  reflectance_db: -8.911296889494619
  name: r1_furn0
- kind: box
  center: [9.102957, 0.562021, 0.225]
  size: [0.673914, 0.437152, 0.45]
  rpy_deg: [0.0, 0.0, 18.308159]
  reflectance_db: -17.147449749074887
  name: r1_furn1
- kind: box
  center: [13.085792, -0.075, 1.4]
  size: [6.104495, 0.15, 2.8]
  reflectance_db: -6.2308835732603045
  name: r2_s_pier_end
- kind: box
  center: [13.085792, 5.075, 1.4]
  size: [6.104495, 0.15, 2.8]
  reflectance_db: -6.2308835732603045
  name: r2_n_pier_end
- kind: box
  center: [16.063039, 0.5, 1.4]
  size: [1.0, 0.15, 2.8]
  rpy_deg: [0.0, 0.0, 90.0]
  reflectance_db: -6.2308835732603045
  name: r2_e_pier0
- kind: box
  center: [16.063039, 1.5, 2.45]
  size: [1.0, 0.15, 0.7]
  rpy_deg: [0.0, 0.0, 90.0]
  reflectance_db: -6.2308835732603045
  name: r2_e_lintel0
- kind: box
  center: [16.063039, 3.5, 1.4]
  size: [3.0, 0.15, 2.8]
  rpy_deg: [0.0, 0.0, 90.0]
  reflectance_db: -6.2308835732603045
  name: r2_e_pier_end
- kind: box
  center: [13.085792, 2.5, 2.9]
  size: [6.104495, 5.3, 0.2]
  reflectance_db: -6.0
  name: r2_ceiling
- kind: box
  center: [11.30009, 2.072739, 0.225]
  size: [1.652577, 0.855537, 0.45]
  rpy_deg: [0.0, 0.0, -20.21659]
  reflectance_db: -5.017962685513973
  name: r2_furn0
- kind: box
  center: [11.416575, 2.695288, 0.225]
  size: [1.255372, 0.538998, 0.45]
  rpy_deg: [0.0, 0.0, 8.218837]
  reflectance_db: -15.127990292987043
  name: r2_furn1
- kind: box
  center: [11.509735, 1.860125, 0.225]
  size: [1.300833, 0.61124, 0.45]
  rpy_deg: [0.0, 0.0, -6.283906]
  reflectance_db: -6.310417479453578
  name: r2_furn2
- kind: cylinder
  center: [11.014751, 4.7, 0.0]
  radius: 0.2
  height: 2.8
  name: r2_column
- kind: box
  center: [18.181073, -0.075, 1.4]
  size: [4.386067, 0.15, 2.8]
  reflectance_db: -6.753991891713149
  name: r3_s_pier_end
- kind: box
  center: [18.181073, 5.075, 1.4]
  size: [4.386067, 0.15, 2.8]
  reflectance_db: -6.753991891713149
  name: r3_n_pier_end
- kind: box
  center: [20.299106, 2.5, 1.4]
  size: [5.0, 0.15, 2.8]
  rpy_deg: [0.0, 0.0, 90.0]
  reflectance_db: -6.753991891713149
  name: r3_e_pier_end
- kind: box
  center: [18.181073, 2.5, 2.9]
  size: [4.386067, 5.3, 0.2]
  reflectance_db: -6.0
  name: r3_ceiling
- kind: box
  center: [18.726394, 1.115693, 0.6]
  size: [0.493451, 0.883841, 1.2]
  rpy_deg: [0.0, 0.0, -2.103376]
  reflectance_db: -19.26016016930699
  name: r3_furn0
- kind: box
  center: [19.291464, 1.191375, 0.45]
  size: [0.587781, 0.707209, 0.9]
  rpy_deg: [0.0, 0.0, -29.311866]
  reflectance_db: -18.986520548550935
  name: r3_furn1
- kind: box
  center: [17.267484, 3.364277, 0.225]
  size: [0.568196, 0.651124, 0.45]
  rpy_deg: [0.0, 0.0, 2.490821]
  reflectance_db: -15.680600717434558
  name: r3_furn2
- kind: cylinder
  center: [19.386983, 4.7, 0.0]
  radius: 0.2
  height: 2.8
  name: r3_column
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
