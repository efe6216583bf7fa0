name: courtyard_georef
description: 'The courtyard with ten 145 mm sphere targets on poles along the walk, each surveyed as a control point (2 mm):
  the georeferenced campaign of issue 19 (control points in a projected CRS; the scene''s world frame is the ENU frame of
  its site reference, sim/georeferenced.py).'
sky_open: true
rtk: true
people_per_scan: 2
flags: {}
site: {}
free_areas:
- [2.0, 2.0, 34.0, 22.0]
- [7.0, -38.0, 13.0, -1.0]
setups:
- {x: 10.0, y: -32.0}
- {x: 10.0, y: -22.0, yaw_deg: 45.0}
- {x: 10.0, y: -12.0, yaw_deg: 100.0}
- {x: 10.0, y: -2.0, yaw_deg: 150.0}
- {x: 8.0, y: 6.0, yaw_deg: 200.0}
- {x: 18.0, y: 6.0, yaw_deg: 250.0}
- {x: 28.0, y: 8.0, yaw_deg: 300.0}
- {x: 28.0, y: 18.0, yaw_deg: 350.0}
- {x: 18.0, y: 18.0, yaw_deg: 30.0}
- {x: 8.0, y: 17.0, yaw_deg: 70.0}
control_points:
- name: GCP0
  xyz: [7.8, -27.0, 1.5]
  sigma_m: 0.002
- name: GCP1
  xyz: [12.3, -17.0, 1.4]
  sigma_m: 0.002
- name: GCP2
  xyz: [7.8, -6.0, 1.6]
  sigma_m: 0.002
- name: GCP3
  xyz: [12.5, 2.5, 1.5]
  sigma_m: 0.002
- name: GCP4
  xyz: [23.0, 3.0, 1.5]
  sigma_m: 0.002
- name: GCP5
  xyz: [32.0, 12.0, 1.5]
  sigma_m: 0.002
- name: GCP6
  xyz: [23.0, 15.0, 1.4]
  sigma_m: 0.002
- name: GCP7
  xyz: [13.0, 21.0, 1.5]
  sigma_m: 0.002
- name: GCP8
  xyz: [4.0, 11.0, 1.6]
  sigma_m: 0.002
- name: GCP9
  xyz: [31.5, 21.0, 1.6]
  sigma_m: 0.002
primitives:
- {kind: plane, reflectance_db: -13.0, name: pavement}
- kind: box
  center: [18.0, 24.2, 7.5]
  size: [36.0, 0.4, 15.0]
  rpy_deg: [0.0, 0.0, 180.0]
  reflectance_db: -16.0
  name: north_glass
- kind: box
  center: [35.37, 23.875, 7.5]
  size: [1.26, 0.25, 15.0]
  rpy_deg: [0.0, 0.0, 180.0]
  reflectance_db: -7.0
  name: north_pier0
- kind: box
  center: [32.4, 23.875, 7.5]
  size: [1.26, 0.25, 15.0]
  rpy_deg: [0.0, 0.0, 180.0]
  reflectance_db: -7.0
  name: north_pier1
- kind: box
  center: [28.8, 23.875, 7.5]
  size: [1.26, 0.25, 15.0]
  rpy_deg: [0.0, 0.0, 180.0]
  reflectance_db: -7.0
  name: north_pier2
- kind: box
  center: [25.2, 23.875, 7.5]
  size: [1.26, 0.25, 15.0]
  rpy_deg: [0.0, 0.0, 180.0]
  reflectance_db: -7.0
  name: north_pier3
- kind: box
  center: [21.6, 23.875, 7.5]
  size: [1.26, 0.25, 15.0]
  rpy_deg: [0.0, 0.0, 180.0]
  reflectance_db: -7.0
  name: north_pier4
- kind: box
  center: [18.0, 23.875, 7.5]
  size: [1.26, 0.25, 15.0]
  rpy_deg: [0.0, 0.0, 180.0]
  reflectance_db: -7.0
  name: north_pier5
- kind: box
  center: [14.4, 23.875, 7.5]
  size: [1.26, 0.25, 15.0]
  rpy_deg: [0.0, 0.0, 180.0]
  reflectance_db: -7.0
  name: north_pier6
- kind: box
  center: [10.8, 23.875, 7.5]
  size: [1.26, 0.25, 15.0]
  rpy_deg: [0.0, 0.0, 180.0]
  reflectance_db: -7.0
  name: north_pier7
- kind: box
  center: [7.2, 23.875, 7.5]
  size: [1.26, 0.25, 15.0]
  rpy_deg: [0.0, 0.0, 180.0]
  reflectance_db: -7.0
  name: north_pier8
- kind: box
  center: [3.6, 23.875, 7.5]
  size: [1.26, 0.25, 15.0]
  rpy_deg: [0.0, 0.0, 180.0]
  reflectance_db: -7.0
  name: north_pier9
- kind: box
  center: [0.63, 23.875, 7.5]
  size: [1.26, 0.25, 15.0]
  rpy_deg: [0.0, 0.0, 180.0]
  reflectance_db: -7.0
  name: north_pier10
- kind: box
  center: [18.0, 23.875, 0.45]
  size: [36.0, 0.25, 0.9]
  rpy_deg: [0.0, 0.0, 180.0]
  name: north_band0
- kind: box
  center: [18.0, 23.875, 3.0]
  size: [36.0, 0.25, 0.8]
  rpy_deg: [0.0, 0.0, 180.0]
  name: north_band1
- kind: box
  center: [18.0, 23.875, 6.0]
  size: [36.0, 0.25, 0.8]
  rpy_deg: [0.0, 0.0, 180.0]
  name: north_band2
- kind: box
  center: [18.0, 23.875, 9.0]
  size: [36.0, 0.25, 0.8]
  rpy_deg: [0.0, 0.0, 180.0]
  name: north_band3
- kind: box
  center: [18.0, 23.875, 12.0]
  size: [36.0, 0.25, 0.8]
  rpy_deg: [0.0, 0.0, 180.0]
  name: north_band4
- kind: box
  center: [18.0, 23.875, 14.55]
  size: [36.0, 0.25, 0.9]
  rpy_deg: [0.0, 0.0, 180.0]
  name: north_band5
- kind: box
  center: [19.8, 23.15, 3.325]
  size: [2.52, 1.2, 0.15]
  rpy_deg: [0.0, 0.0, 180.0]
  reflectance_db: -9.0
  name: north_balc1_4
- kind: box
  center: [19.8, 22.575, 3.9]
  size: [2.52, 0.05, 1.0]
  rpy_deg: [0.0, 0.0, 180.0]
  reflectance_db: -12.0
  steel: true
  name: north_rail1_4
- kind: box
  center: [12.6, 23.15, 3.325]
  size: [2.52, 1.2, 0.15]
  rpy_deg: [0.0, 0.0, 180.0]
  reflectance_db: -9.0
  name: north_balc1_6
- kind: box
  center: [12.6, 22.575, 3.9]
  size: [2.52, 0.05, 1.0]
  rpy_deg: [0.0, 0.0, 180.0]
  reflectance_db: -12.0
  steel: true
  name: north_rail1_6
- kind: box
  center: [5.4, 23.15, 3.325]
  size: [2.52, 1.2, 0.15]
  rpy_deg: [0.0, 0.0, 180.0]
  reflectance_db: -9.0
  name: north_balc1_8
- kind: box
  center: [5.4, 22.575, 3.9]
  size: [2.52, 0.05, 1.0]
  rpy_deg: [0.0, 0.0, 180.0]
  reflectance_db: -12.0
  steel: true
  name: north_rail1_8
- kind: box
  center: [34.2, 23.15, 6.325]
  size: [2.52, 1.2, 0.15]
  rpy_deg: [0.0, 0.0, 180.0]
  reflectance_db: -9.0
  name: north_balc2_0
- kind: box
  center: [34.2, 22.575, 6.9]
  size: [2.52, 0.05, 1.0]
  rpy_deg: [0.0, 0.0, 180.0]
  reflectance_db: -12.0
  steel: true
  name: north_rail2_0
- kind: box
  center: [27.0, 23.15, 6.325]
  size: [2.52, 1.2, 0.15]
  rpy_deg: [0.0, 0.0, 180.0]
  reflectance_db: -9.0
  name: north_balc2_2
- kind: box
  center: [27.0, 22.575, 6.9]
  size: [2.52, 0.05, 1.0]
  rpy_deg: [0.0, 0.0, 180.0]
  reflectance_db: -12.0
  steel: true
  name: north_rail2_2
- kind: box
  center: [19.8, 23.15, 6.325]
  size: [2.52, 1.2, 0.15]
  rpy_deg: [0.0, 0.0, 180.0]
  reflectance_db: -9.0
  name: north_balc2_4
- kind: box
  center: [19.8, 22.575, 6.9]
  size: [2.52, 0.05, 1.0]
  rpy_deg: [0.0, 0.0, 180.0]
  reflectance_db: -12.0
  steel: true
  name: north_rail2_4
- kind: box
  center: [12.6, 23.15, 6.325]
  size: [2.52, 1.2, 0.15]
  rpy_deg: [0.0, 0.0, 180.0]
  reflectance_db: -9.0
  name: north_balc2_6
- kind: box
  center: [12.6, 22.575, 6.9]
  size: [2.52, 0.05, 1.0]
  rpy_deg: [0.0, 0.0, 180.0]
  reflectance_db: -12.0
  steel: true
  name: north_rail2_6
- kind: box
  center: [27.0, 23.15, 9.325]
  size: [2.52, 1.2, 0.15]
  rpy_deg: [0.0, 0.0, 180.0]
  reflectance_db: -9.0
  name: north_balc3_2
- kind: box
  center: [27.0, 22.575, 9.9]
  size: [2.52, 0.05, 1.0]
  rpy_deg: [0.0, 0.0, 180.0]
  reflectance_db: -12.0
  steel: true
  name: north_rail3_2
- kind: box
  center: [19.8, 23.15, 9.325]
  size: [2.52, 1.2, 0.15]
  rpy_deg: [0.0, 0.0, 180.0]
  reflectance_db: -9.0
  name: north_balc3_4
- kind: box
  center: [19.8, 22.575, 9.9]
  size: [2.52, 0.05, 1.0]
  rpy_deg: [0.0, 0.0, 180.0]
  reflectance_db: -12.0
  steel: true
  name: north_rail3_4
- kind: box
  center: [27.0, 23.15, 12.325]
  size: [2.52, 1.2, 0.15]
  rpy_deg: [0.0, 0.0, 180.0]
  reflectance_db: -9.0
  name: north_balc4_2
- kind: box
  center: [27.0, 22.575, 12.9]
  size: [2.52, 0.05, 1.0]
  rpy_deg: [0.0, 0.0, 180.0]
  reflectance_db: -12.0
  steel: true
  name: north_rail4_2
- kind: box
  center: [19.8, 23.15, 12.325]
  size: [2.52, 1.2, 0.15]
  rpy_deg: [0.0, 0.0, 180.0]
  reflectance_db: -9.0
  name: north_balc4_4
- kind: box
  center: [19.8, 22.575, 12.9]
  size: [2.52, 0.05, 1.0]
  rpy_deg: [0.0, 0.0, 180.0]
  reflectance_db: -12.0
  steel: true
  name: north_rail4_4
- kind: box
  center: [5.4, 23.15, 12.325]
  size: [2.52, 1.2, 0.15]
  rpy_deg: [0.0, 0.0, 180.0]
  reflectance_db: -9.0
  name: north_balc4_8
- kind: box
  center: [5.4, 22.575, 12.9]
  size: [2.52, 0.05, 1.0]
  rpy_deg: [0.0, 0.0, 180.0]
  reflectance_db: -12.0
  steel: true
  name: north_rail4_8
- kind: box
  center: [-0.2, 12.0, 6.0]
  size: [24.0, 0.4, 12.0]
  rpy_deg: [0.0, 0.0, -90.0]
  reflectance_db: -16.0
  name: west_glass
- kind: box
  center: [0.125, 23.4, 6.0]
  size: [1.2, 0.25, 12.0]
  rpy_deg: [0.0, 0.0, -90.0]
  reflectance_db: -7.0
  name: west_pier0
- kind: box
  center: [0.125, 20.571429, 6.0]
  size: [1.2, 0.25, 12.0]
  rpy_deg: [0.0, 0.0, -90.0]
  reflectance_db: -7.0
  name: west_pier1
- kind: box
  center: [0.125, 17.142857, 6.0]
  size: [1.2, 0.25, 12.0]
  rpy_deg: [0.0, 0.0, -90.0]
  reflectance_db: -7.0
  name: west_pier2
- kind: box
  center: [0.125, 13.714286, 6.0]
  size: [1.2, 0.25, 12.0]
  rpy_deg: [0.0, 0.0, -90.0]
  reflectance_db: -7.0
  name: west_pier3
- kind: box
  center: [0.125, 10.285714, 6.0]
  size: [1.2, 0.25, 12.0]
  rpy_deg: [0.0, 0.0, -90.0]
  reflectance_db: -7.0
  name: west_pier4
- kind: box
  center: [0.125, 6.857143, 6.0]
  size: [1.2, 0.25, 12.0]
  rpy_deg: [0.0, 0.0, -90.0]
  reflectance_db: -7.0
  name: west_pier5
- kind: box
  center: [0.125, 3.428571, 6.0]
  size: [1.2, 0.25, 12.0]
  rpy_deg: [0.0, 0.0, -90.0]
  reflectance_db: -7.0
  name: west_pier6
- kind: box
  center: [0.125, 0.6, 6.0]
  size: [1.2, 0.25, 12.0]
  rpy_deg: [0.0, 0.0, -90.0]
  reflectance_db: -7.0
  name: west_pier7
- kind: box
  center: [0.125, 12.0, 0.45]
  size: [24.0, 0.25, 0.9]
  rpy_deg: [0.0, 0.0, -90.0]
  name: west_band0
- kind: box
  center: [0.125, 12.0, 3.0]
  size: [24.0, 0.25, 0.8]
  rpy_deg: [0.0, 0.0, -90.0]
  name: west_band1
- kind: box
  center: [0.125, 12.0, 6.0]
  size: [24.0, 0.25, 0.8]
  rpy_deg: [0.0, 0.0, -90.0]
  name: west_band2
- kind: box
  center: [0.125, 12.0, 9.0]
  size: [24.0, 0.25, 0.8]
  rpy_deg: [0.0, 0.0, -90.0]
  name: west_band3
- kind: box
  center: [0.125, 12.0, 11.55]
  size: [24.0, 0.25, 0.9]
  rpy_deg: [0.0, 0.0, -90.0]
  name: west_band4
- kind: box
  center: [36.2, 12.0, 6.0]
  size: [24.0, 0.4, 12.0]
  rpy_deg: [0.0, 0.0, 90.0]
  reflectance_db: -16.0
  name: east_glass
- kind: box
  center: [35.875, 0.6, 6.0]
  size: [1.2, 0.25, 12.0]
  rpy_deg: [0.0, 0.0, 90.0]
  reflectance_db: -7.0
  name: east_pier0
- kind: box
  center: [35.875, 3.428571, 6.0]
  size: [1.2, 0.25, 12.0]
  rpy_deg: [0.0, 0.0, 90.0]
  reflectance_db: -7.0
  name: east_pier1
- kind: box
  center: [35.875, 6.857143, 6.0]
  size: [1.2, 0.25, 12.0]
  rpy_deg: [0.0, 0.0, 90.0]
  reflectance_db: -7.0
  name: east_pier2
- kind: box
  center: [35.875, 10.285714, 6.0]
  size: [1.2, 0.25, 12.0]
  rpy_deg: [0.0, 0.0, 90.0]
  reflectance_db: -7.0
  name: east_pier3
- kind: box
  center: [35.875, 13.714286, 6.0]
  size: [1.2, 0.25, 12.0]
  rpy_deg: [0.0, 0.0, 90.0]
  reflectance_db: -7.0
  name: east_pier4
- kind: box
  center: [35.875, 17.142857, 6.0]
  size: [1.2, 0.25, 12.0]
  rpy_deg: [0.0, 0.0, 90.0]
  reflectance_db: -7.0
  name: east_pier5
- kind: box
  center: [35.875, 20.571429, 6.0]
  size: [1.2, 0.25, 12.0]
  rpy_deg: [0.0, 0.0, 90.0]
  reflectance_db: -7.0
  name: east_pier6
- kind: box
  center: [35.875, 23.4, 6.0]
  size: [1.2, 0.25, 12.0]
  rpy_deg: [0.0, 0.0, 90.0]
  reflectance_db: -7.0
  name: east_pier7
- kind: box
  center: [35.875, 12.0, 0.45]
  size: [24.0, 0.25, 0.9]
  rpy_deg: [0.0, 0.0, 90.0]
  name: east_band0
- kind: box
  center: [35.875, 12.0, 3.0]
  size: [24.0, 0.25, 0.8]
  rpy_deg: [0.0, 0.0, 90.0]
  name: east_band1
- kind: box
  center: [35.875, 12.0, 6.0]
  size: [24.0, 0.25, 0.8]
  rpy_deg: [0.0, 0.0, 90.0]
  name: east_band2
- kind: box
  center: [35.875, 12.0, 9.0]
  size: [24.0, 0.25, 0.8]
  rpy_deg: [0.0, 0.0, 90.0]
  name: east_band3
- kind: box
  center: [35.875, 12.0, 11.55]
  size: [24.0, 0.25, 0.9]
  rpy_deg: [0.0, 0.0, 90.0]
  name: east_band4
- kind: box
  center: [35.15, 1.714286, 3.325]
  size: [2.4, 1.2, 0.15]
  rpy_deg: [0.0, 0.0, 90.0]
  reflectance_db: -9.0
  name: east_balc1_0
- kind: box
  center: [34.575, 1.714286, 3.9]
  size: [2.4, 0.05, 1.0]
  rpy_deg: [0.0, 0.0, 90.0]
  reflectance_db: -12.0
  steel: true
  name: east_rail1_0
- kind: box
  center: [35.15, 8.571429, 3.325]
  size: [2.4, 1.2, 0.15]
  rpy_deg: [0.0, 0.0, 90.0]
  reflectance_db: -9.0
  name: east_balc1_2
- kind: box
  center: [34.575, 8.571429, 3.9]
  size: [2.4, 0.05, 1.0]
  rpy_deg: [0.0, 0.0, 90.0]
  reflectance_db: -12.0
  steel: true
  name: east_rail1_2
- kind: box
  center: [35.15, 22.285714, 3.325]
  size: [2.4, 1.2, 0.15]
  rpy_deg: [0.0, 0.0, 90.0]
  reflectance_db: -9.0
  name: east_balc1_6
- kind: box
  center: [34.575, 22.285714, 3.9]
  size: [2.4, 0.05, 1.0]
  rpy_deg: [0.0, 0.0, 90.0]
  reflectance_db: -12.0
  steel: true
  name: east_rail1_6
- kind: box
  center: [35.15, 15.428571, 6.325]
  size: [2.4, 1.2, 0.15]
  rpy_deg: [0.0, 0.0, 90.0]
  reflectance_db: -9.0
  name: east_balc2_4
- kind: box
  center: [34.575, 15.428571, 6.9]
  size: [2.4, 0.05, 1.0]
  rpy_deg: [0.0, 0.0, 90.0]
  reflectance_db: -12.0
  steel: true
  name: east_rail2_4
- kind: box
  center: [35.15, 8.571429, 9.325]
  size: [2.4, 1.2, 0.15]
  rpy_deg: [0.0, 0.0, 90.0]
  reflectance_db: -9.0
  name: east_balc3_2
- kind: box
  center: [34.575, 8.571429, 9.9]
  size: [2.4, 0.05, 1.0]
  rpy_deg: [0.0, 0.0, 90.0]
  reflectance_db: -12.0
  steel: true
  name: east_rail3_2
- kind: box
  center: [35.15, 22.285714, 9.325]
  size: [2.4, 1.2, 0.15]
  rpy_deg: [0.0, 0.0, 90.0]
  reflectance_db: -9.0
  name: east_balc3_6
- kind: box
  center: [34.575, 22.285714, 9.9]
  size: [2.4, 0.05, 1.0]
  rpy_deg: [0.0, 0.0, 90.0]
  reflectance_db: -12.0
  steel: true
  name: east_rail3_6
- kind: box
  center: [25.0, -0.2, 6.0]
  size: [22.0, 0.4, 12.0]
  reflectance_db: -16.0
  name: south_e_glass
- kind: box
  center: [14.641667, 0.125, 6.0]
  size: [1.283333, 0.25, 12.0]
  reflectance_db: -7.0
  name: south_e_pier0
- kind: box
  center: [17.666667, 0.125, 6.0]
  size: [1.283333, 0.25, 12.0]
  reflectance_db: -7.0
  name: south_e_pier1
- kind: box
  center: [21.333333, 0.125, 6.0]
  size: [1.283333, 0.25, 12.0]
  reflectance_db: -7.0
  name: south_e_pier2
- kind: box
  center: [25.0, 0.125, 6.0]
  size: [1.283333, 0.25, 12.0]
  reflectance_db: -7.0
  name: south_e_pier3
- kind: box
  center: [28.666667, 0.125, 6.0]
  size: [1.283333, 0.25, 12.0]
  reflectance_db: -7.0
  name: south_e_pier4
- kind: box
  center: [32.333333, 0.125, 6.0]
  size: [1.283333, 0.25, 12.0]
  reflectance_db: -7.0
  name: south_e_pier5
- kind: box
  center: [35.358333, 0.125, 6.0]
  size: [1.283333, 0.25, 12.0]
  reflectance_db: -7.0
  name: south_e_pier6
- kind: box
  center: [25.0, 0.125, 0.45]
  size: [22.0, 0.25, 0.9]
  name: south_e_band0
- kind: box
  center: [25.0, 0.125, 3.0]
  size: [22.0, 0.25, 0.8]
  name: south_e_band1
- kind: box
  center: [25.0, 0.125, 6.0]
  size: [22.0, 0.25, 0.8]
  name: south_e_band2
- kind: box
  center: [25.0, 0.125, 9.0]
  size: [22.0, 0.25, 0.8]
  name: south_e_band3
- kind: box
  center: [25.0, 0.125, 11.55]
  size: [22.0, 0.25, 0.9]
  name: south_e_band4
- kind: box
  center: [3.0, -0.2, 6.0]
  size: [6.0, 0.4, 12.0]
  reflectance_db: -16.0
  name: south_w_glass
- kind: box
  center: [0.525, 0.125, 6.0]
  size: [1.05, 0.25, 12.0]
  reflectance_db: -7.0
  name: south_w_pier0
- kind: box
  center: [3.0, 0.125, 6.0]
  size: [1.05, 0.25, 12.0]
  reflectance_db: -7.0
  name: south_w_pier1
- kind: box
  center: [5.475, 0.125, 6.0]
  size: [1.05, 0.25, 12.0]
  reflectance_db: -7.0
  name: south_w_pier2
- kind: box
  center: [3.0, 0.125, 0.45]
  size: [6.0, 0.25, 0.9]
  name: south_w_band0
- kind: box
  center: [3.0, 0.125, 3.0]
  size: [6.0, 0.25, 0.8]
  name: south_w_band1
- kind: box
  center: [3.0, 0.125, 6.0]
  size: [6.0, 0.25, 0.8]
  name: south_w_band2
- kind: box
  center: [3.0, 0.125, 9.0]
  size: [6.0, 0.25, 0.8]
  name: south_w_band3
- kind: box
  center: [3.0, 0.125, 11.55]
  size: [6.0, 0.25, 0.9]
  name: south_w_band4
- kind: box
  center: [5.8, -20.0, 6.0]
  size: [40.0, 0.4, 12.0]
  rpy_deg: [0.0, 0.0, -90.0]
  reflectance_db: -16.0
  name: street_w_glass
- kind: box
  center: [6.125, -0.7, 6.0]
  size: [1.4, 0.25, 12.0]
  rpy_deg: [0.0, 0.0, -90.0]
  reflectance_db: -7.0
  name: street_w_pier0
- kind: box
  center: [6.125, -4.0, 6.0]
  size: [1.4, 0.25, 12.0]
  rpy_deg: [0.0, 0.0, -90.0]
  reflectance_db: -7.0
  name: street_w_pier1
- kind: box
  center: [6.125, -8.0, 6.0]
  size: [1.4, 0.25, 12.0]
  rpy_deg: [0.0, 0.0, -90.0]
  reflectance_db: -7.0
  name: street_w_pier2
- kind: box
  center: [6.125, -12.0, 6.0]
  size: [1.4, 0.25, 12.0]
  rpy_deg: [0.0, 0.0, -90.0]
  reflectance_db: -7.0
  name: street_w_pier3
- kind: box
  center: [6.125, -16.0, 6.0]
  size: [1.4, 0.25, 12.0]
  rpy_deg: [0.0, 0.0, -90.0]
  reflectance_db: -7.0
  name: street_w_pier4
- kind: box
  center: [6.125, -20.0, 6.0]
  size: [1.4, 0.25, 12.0]
  rpy_deg: [0.0, 0.0, -90.0]
  reflectance_db: -7.0
  name: street_w_pier5
- kind: box
  center: [6.125, -24.0, 6.0]
  size: [1.4, 0.25, 12.0]
  rpy_deg: [0.0, 0.0, -90.0]
  reflectance_db: -7.0
  name: street_w_pier6
- kind: box
  center: [6.125, -28.0, 6.0]
  size: [1.4, 0.25, 12.0]
  rpy_deg: [0.0, 0.0, -90.0]
  reflectance_db: -7.0
  name: street_w_pier7
- kind: box
  center: [6.125, -32.0, 6.0]
  size: [1.4, 0.25, 12.0]
  rpy_deg: [0.0, 0.0, -90.0]
  reflectance_db: -7.0
  name: street_w_pier8
- kind: box
  center: [6.125, -36.0, 6.0]
  size: [1.4, 0.25, 12.0]
  rpy_deg: [0.0, 0.0, -90.0]
  reflectance_db: -7.0
  name: street_w_pier9
- kind: box
  center: [6.125, -39.3, 6.0]
  size: [1.4, 0.25, 12.0]
  rpy_deg: [0.0, 0.0, -90.0]
  reflectance_db: -7.0
  name: street_w_pier10
- kind: box
  center: [6.125, -20.0, 0.45]
  size: [40.0, 0.25, 0.9]
  rpy_deg: [0.0, 0.0, -90.0]
  name: street_w_band0
- kind: box
  center: [6.125, -20.0, 3.0]
  size: [40.0, 0.25, 0.8]
  rpy_deg: [0.0, 0.0, -90.0]
  name: street_w_band1
- kind: box
  center: [6.125, -20.0, 6.0]
  size: [40.0, 0.25, 0.8]
  rpy_deg: [0.0, 0.0, -90.0]
  name: street_w_band2
- kind: box
  center: [6.125, -20.0, 9.0]
  size: [40.0, 0.25, 0.8]
  rpy_deg: [0.0, 0.0, -90.0]
  name: street_w_band3
- kind: box
  center: [6.125, -20.0, 11.55]
  size: [40.0, 0.25, 0.9]
  rpy_deg: [0.0, 0.0, -90.0]
  name: street_w_band4
- kind: box
  center: [14.2, -20.0, 6.0]
  size: [40.0, 0.4, 12.0]
  rpy_deg: [0.0, 0.0, 90.0]
  reflectance_db: -16.0
  name: street_e_glass
- kind: box
  center: [13.875, -39.3, 6.0]
  size: [1.4, 0.25, 12.0]
  rpy_deg: [0.0, 0.0, 90.0]
  reflectance_db: -7.0
  name: street_e_pier0
- kind: box
  center: [13.875, -36.0, 6.0]
  size: [1.4, 0.25, 12.0]
  rpy_deg: [0.0, 0.0, 90.0]
  reflectance_db: -7.0
  name: street_e_pier1
- kind: box
  center: [13.875, -32.0, 6.0]
  size: [1.4, 0.25, 12.0]
  rpy_deg: [0.0, 0.0, 90.0]
  reflectance_db: -7.0
  name: street_e_pier2
- kind: box
  center: [13.875, -28.0, 6.0]
  size: [1.4, 0.25, 12.0]
  rpy_deg: [0.0, 0.0, 90.0]
  reflectance_db: -7.0
  name: street_e_pier3
- kind: box
  center: [13.875, -24.0, 6.0]
  size: [1.4, 0.25, 12.0]
  rpy_deg: [0.0, 0.0, 90.0]
  reflectance_db: -7.0
  name: street_e_pier4
- kind: box
  center: [13.875, -20.0, 6.0]
  size: [1.4, 0.25, 12.0]
  rpy_deg: [0.0, 0.0, 90.0]
  reflectance_db: -7.0
  name: street_e_pier5
- kind: box
  center: [13.875, -16.0, 6.0]
  size: [1.4, 0.25, 12.0]
  rpy_deg: [0.0, 0.0, 90.0]
  reflectance_db: -7.0
  name: street_e_pier6
- kind: box
  center: [13.875, -12.0, 6.0]
  size: [1.4, 0.25, 12.0]
  rpy_deg: [0.0, 0.0, 90.0]
  reflectance_db: -7.0
  name: street_e_pier7
- kind: box
  center: [13.875, -8.0, 6.0]
  size: [1.4, 0.25, 12.0]
  rpy_deg: [0.0, 0.0, 90.0]
  reflectance_db: -7.0
  name: street_e_pier8
- kind: box
  center: [13.875, -4.0, 6.0]
  size: [1.4, 0.25, 12.0]
  rpy_deg: [0.0, 0.0, 90.0]
  reflectance_db: -7.0
  name: street_e_pier9
- kind: box
  center: [13.875, -0.7, 6.0]
  size: [1.4, 0.25, 12.0]
  rpy_deg: [0.0, 0.0, 90.0]
  reflectance_db: -7.0
  name: street_e_pier10
- kind: box
  center: [13.875, -20.0, 0.45]
  size: [40.0, 0.25, 0.9]
  rpy_deg: [0.0, 0.0, 90.0]
  name: street_e_band0
- kind: box
  center: [13.875, -20.0, 3.0]
  size: [40.0, 0.25, 0.8]
  rpy_deg: [0.0, 0.0, 90.0]
  name: street_e_band1
- kind: box
  center: [13.875, -20.0, 6.0]
  size: [40.0, 0.25, 0.8]
  rpy_deg: [0.0, 0.0, 90.0]
  name: street_e_band2
- kind: box
  center: [13.875, -20.0, 9.0]
  size: [40.0, 0.25, 0.8]
  rpy_deg: [0.0, 0.0, 90.0]
  name: street_e_band3
- kind: box
  center: [13.875, -20.0, 11.55]
  size: [40.0, 0.25, 0.9]
  rpy_deg: [0.0, 0.0, 90.0]
  name: street_e_band4
- kind: cylinder
  center: [10.0, 12.0, 0.0]
  radius: 0.25
  height: 6.0
  reflectance_db: -11.0
  name: tree0
- kind: cylinder
  center: [18.0, 12.0, 0.0]
  radius: 0.25
  height: 6.0
  reflectance_db: -11.0
  name: tree1
- kind: cylinder
  center: [26.0, 12.0, 0.0]
  radius: 0.25
  height: 6.0
  reflectance_db: -11.0
  name: tree2
- kind: cylinder
  center: [7.0, -10.0, 0.0]
  radius: 0.07
  height: 5.0
  reflectance_db: -5.0
  steel: true
  name: lamp0
- kind: cylinder
  center: [7.0, -22.0, 0.0]
  radius: 0.07
  height: 5.0
  reflectance_db: -5.0
  steel: true
  name: lamp1
- kind: cylinder
  center: [7.0, -34.0, 0.0]
  radius: 0.07
  height: 5.0
  reflectance_db: -5.0
  steel: true
  name: lamp2
- kind: box
  center: [30.0, 4.0, 0.75]
  size: [4.5, 1.8, 1.5]
  rpy_deg: [0.0, 0.0, 90.0]
  reflectance_db: -18.0
  steel: true
  name: car
- kind: box
  center: [4.0, 20.0, 0.5]
  size: [2.0, 0.6, 1.0]
  reflectance_db: -10.0
  name: bench
- kind: box
  center: [20.0, 20.0, 0.4]
  size: [6.0, 3.0, 0.8]
  reflectance_db: -9.0
  name: planter
- kind: sphere
  center: [7.8, -27.0, 1.5]
  radius: 0.0725
  reflectance_db: 3.0
  name: sphere0
- kind: cylinder
  center: [7.8, -27.0, 0.0]
  radius: 0.012
  height: 1.4275
  reflectance_db: -10.0
  name: sphere0_pole
- kind: sphere
  center: [12.3, -17.0, 1.4]
  radius: 0.0725
  reflectance_db: 3.0
  name: sphere1
- kind: cylinder
  center: [12.3, -17.0, 0.0]
  radius: 0.012
  height: 1.3275
  reflectance_db: -10.0
  name: sphere1_pole
- kind: sphere
  center: [7.8, -6.0, 1.6]
  radius: 0.0725
  reflectance_db: 3.0
  name: sphere2
- kind: cylinder
  center: [7.8, -6.0, 0.0]
  radius: 0.012
  height: 1.5275
  reflectance_db: -10.0
  name: sphere2_pole
- kind: sphere
  center: [12.5, 2.5, 1.5]
  radius: 0.0725
  reflectance_db: 3.0
  name: sphere3
- kind: cylinder
  center: [12.5, 2.5, 0.0]
  radius: 0.012
  height: 1.4275
  reflectance_db: -10.0
  name: sphere3_pole
- kind: sphere
  center: [23.0, 3.0, 1.5]
  radius: 0.0725
  reflectance_db: 3.0
  name: sphere4
- kind: cylinder
  center: [23.0, 3.0, 0.0]
  radius: 0.012
  height: 1.4275
  reflectance_db: -10.0
  name: sphere4_pole
- kind: sphere
  center: [32.0, 12.0, 1.5]
  radius: 0.0725
  reflectance_db: 3.0
  name: sphere5
- kind: cylinder
  center: [32.0, 12.0, 0.0]
  radius: 0.012
  height: 1.4275
  reflectance_db: -10.0
  name: sphere5_pole
- kind: sphere
  center: [23.0, 15.0, 1.4]
  radius: 0.0725
  reflectance_db: 3.0
  name: sphere6
- kind: cylinder
  center: [23.0, 15.0, 0.0]
  radius: 0.012
  height: 1.3275
  reflectance_db: -10.0
  name: sphere6_pole
- kind: sphere
  center: [13.0, 21.0, 1.5]
  radius: 0.0725
  reflectance_db: 3.0
  name: sphere7
- kind: cylinder
  center: [13.0, 21.0, 0.0]
  radius: 0.012
  height: 1.4275
  reflectance_db: -10.0
  name: sphere7_pole
- kind: sphere
  center: [4.0, 11.0, 1.6]
  radius: 0.0725
  reflectance_db: 3.0
  name: sphere8
- kind: cylinder
  center: [4.0, 11.0, 0.0]
  radius: 0.012
  height: 1.5275
  reflectance_db: -10.0
  name: sphere8_pole
- kind: sphere
  center: [31.5, 21.0, 1.6]
  radius: 0.0725
  reflectance_db: 3.0
  name: sphere9
- kind: cylinder
  center: [31.5, 21.0, 0.0]
  radius: 0.012
  height: 1.5275
  reflectance_db: -10.0
  name: sphere9_pole
