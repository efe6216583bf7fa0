name: large_hall
description: A 40 x 25 m hall, 8 m high, column grid 10 m (steel HEB columns at the inner grid, concrete along the walls),
  machinery and racks; 10 setups about 10 m apart.
sky_open: false
rtk: false
people_per_scan: 2
flags: {}
site: {}
free_areas:
- [1.0, 1.0, 39.0, 20.0]
setups:
- {x: 20.0, y: -4.0, yaw_deg: 90.0, sky_open: true, rtk: true, note: outdoors at the gate}
- {x: 20.0, y: 0.0, yaw_deg: 10.0, note: gate}
- {x: 25.0, y: 3.5}
- {x: 34.0, y: 9.0, yaw_deg: 37.0}
- {x: 35.0, y: 18.0, yaw_deg: 74.0}
- {x: 26.0, y: 17.0, yaw_deg: 111.0}
- {x: 16.0, y: 17.0, yaw_deg: 148.0}
- {x: 7.0, y: 18.0, yaw_deg: 185.0}
- {x: 5.0, y: 9.0, yaw_deg: 222.0}
- {x: 12.0, y: 3.5, yaw_deg: 259.0}
control_points: []
primitives:
- {kind: plane, reflectance_db: -14.0, name: floor}
- kind: box
  center: [8.85, -0.15, 4.0]
  size: [18.3, 0.3, 8.0]
  reflectance_db: -7.0
  name: hall_s_pier0
- kind: box
  center: [20.0, -0.15, 5.05]
  size: [4.0, 0.3, 5.9]
  reflectance_db: -7.0
  name: hall_s_lintel0
- kind: box
  center: [31.15, -0.15, 4.0]
  size: [18.3, 0.3, 8.0]
  reflectance_db: -7.0
  name: hall_s_pier_end
- kind: box
  center: [1.85, 25.15, 4.0]
  size: [4.3, 0.3, 8.0]
  reflectance_db: -7.0
  name: hall_n_pier0
- kind: box
  center: [5.5, 25.15, 0.45]
  size: [3.0, 0.3, 0.9]
  reflectance_db: -7.0
  name: hall_n_sill0
- kind: box
  center: [5.5, 25.15, 5.05]
  size: [3.0, 0.3, 5.9]
  reflectance_db: -7.0
  name: hall_n_lintel0
- kind: box
  center: [10.5, 25.15, 4.0]
  size: [7.0, 0.3, 8.0]
  reflectance_db: -7.0
  name: hall_n_pier1
- kind: box
  center: [15.5, 25.15, 0.45]
  size: [3.0, 0.3, 0.9]
  reflectance_db: -7.0
  name: hall_n_sill1
- kind: box
  center: [15.5, 25.15, 5.05]
  size: [3.0, 0.3, 5.9]
  reflectance_db: -7.0
  name: hall_n_lintel1
- kind: box
  center: [20.5, 25.15, 4.0]
  size: [7.0, 0.3, 8.0]
  reflectance_db: -7.0
  name: hall_n_pier2
- kind: box
  center: [25.5, 25.15, 0.45]
  size: [3.0, 0.3, 0.9]
  reflectance_db: -7.0
  name: hall_n_sill2
- kind: box
  center: [25.5, 25.15, 5.05]
  size: [3.0, 0.3, 5.9]
  reflectance_db: -7.0
  name: hall_n_lintel2
- kind: box
  center: [30.5, 25.15, 4.0]
  size: [7.0, 0.3, 8.0]
  reflectance_db: -7.0
  name: hall_n_pier3
- kind: box
  center: [35.5, 25.15, 0.45]
  size: [3.0, 0.3, 0.9]
  reflectance_db: -7.0
  name: hall_n_sill3
- kind: box
  center: [35.5, 25.15, 5.05]
  size: [3.0, 0.3, 5.9]
  reflectance_db: -7.0
  name: hall_n_lintel3
- kind: box
  center: [38.65, 25.15, 4.0]
  size: [3.3, 0.3, 8.0]
  reflectance_db: -7.0
  name: hall_n_pier_end
- kind: box
  center: [-0.15, 12.5, 4.0]
  size: [25.0, 0.3, 8.0]
  rpy_deg: [0.0, 0.0, 90.0]
  reflectance_db: -7.0
  name: hall_w_pier_end
- kind: box
  center: [40.15, 12.5, 4.0]
  size: [25.0, 0.3, 8.0]
  rpy_deg: [0.0, 0.0, 90.0]
  reflectance_db: -7.0
  name: hall_e_pier_end
- kind: box
  center: [20.0, 12.5, 8.15]
  size: [40.6, 25.6, 0.3]
  name: roof
- kind: box
  center: [0.25, 0.25, 4.0]
  size: [0.3, 0.3, 8.0]
  reflectance_db: -6.0
  name: col_0_0
- kind: box
  center: [0.25, 12.5, 4.0]
  size: [0.3, 0.3, 8.0]
  reflectance_db: -6.0
  name: col_0_125
- kind: box
  center: [0.25, 24.75, 4.0]
  size: [0.3, 0.3, 8.0]
  reflectance_db: -6.0
  name: col_0_250
- kind: box
  center: [10.0, 0.25, 4.0]
  size: [0.3, 0.3, 8.0]
  reflectance_db: -6.0
  name: col_10_0
- kind: box
  center: [10.0, 12.5, 4.0]
  size: [0.3, 0.3, 8.0]
  reflectance_db: -10.0
  steel: true
  name: col_10_125
- kind: box
  center: [10.0, 24.75, 4.0]
  size: [0.3, 0.3, 8.0]
  reflectance_db: -6.0
  name: col_10_250
- kind: box
  center: [20.0, 0.25, 4.0]
  size: [0.3, 0.3, 8.0]
  reflectance_db: -6.0
  name: col_20_0
- kind: box
  center: [20.0, 12.5, 4.0]
  size: [0.3, 0.3, 8.0]
  reflectance_db: -10.0
  steel: true
  name: col_20_125
- kind: box
  center: [20.0, 24.75, 4.0]
  size: [0.3, 0.3, 8.0]
  reflectance_db: -6.0
  name: col_20_250
- kind: box
  center: [30.0, 0.25, 4.0]
  size: [0.3, 0.3, 8.0]
  reflectance_db: -6.0
  name: col_30_0
- kind: box
  center: [30.0, 12.5, 4.0]
  size: [0.3, 0.3, 8.0]
  reflectance_db: -10.0
  steel: true
  name: col_30_125
- kind: box
  center: [30.0, 24.75, 4.0]
  size: [0.3, 0.3, 8.0]
  reflectance_db: -6.0
  name: col_30_250
- kind: box
  center: [39.75, 0.25, 4.0]
  size: [0.3, 0.3, 8.0]
  reflectance_db: -6.0
  name: col_40_0
- kind: box
  center: [39.75, 12.5, 4.0]
  size: [0.3, 0.3, 8.0]
  reflectance_db: -6.0
  name: col_40_125
- kind: box
  center: [39.75, 24.75, 4.0]
  size: [0.3, 0.3, 8.0]
  reflectance_db: -6.0
  name: col_40_250
- kind: box
  center: [11.0, 6.5, 1.5]
  size: [3.0, 1.5, 3.0]
  reflectance_db: -16.0
  name: machine0
- kind: box
  center: [29.0, 6.5, 1.5]
  size: [3.0, 1.5, 3.0]
  rpy_deg: [0.0, 0.0, 5.0]
  reflectance_db: -16.0
  name: machine1
- kind: box
  center: [21.0, 8.0, 1.5]
  size: [3.0, 1.5, 3.0]
  rpy_deg: [0.0, 0.0, 10.0]
  reflectance_db: -16.0
  name: machine2
- kind: box
  center: [32.0, 14.0, 1.5]
  size: [3.0, 1.5, 3.0]
  reflectance_db: -16.0
  name: machine3
- kind: box
  center: [5.0, 22.5, 2.5]
  size: [6.0, 1.0, 5.0]
  reflectance_db: -12.0
  steel: true
  name: rack0
- kind: box
  center: [13.0, 22.5, 2.5]
  size: [6.0, 1.0, 5.0]
  reflectance_db: -12.0
  steel: true
  name: rack1
- kind: box
  center: [21.0, 22.5, 2.5]
  size: [6.0, 1.0, 5.0]
  reflectance_db: -12.0
  steel: true
  name: rack2
- kind: box
  center: [29.0, 22.5, 2.5]
  size: [6.0, 1.0, 5.0]
  reflectance_db: -12.0
  steel: true
  name: rack3
- kind: box
  center: [35.0, 5.0, 0.6]
  size: [2.4, 1.2, 1.2]
  reflectance_db: -20.0
  name: pallets
- kind: box
  center: [4.0, 8.0, 1.0]
  size: [2.0, 2.0, 2.0]
  rpy_deg: [0.0, 0.0, 30.0]
  reflectance_db: -9.0
  name: crate
