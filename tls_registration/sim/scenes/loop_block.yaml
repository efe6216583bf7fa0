name: loop_block
description: ring corridor around a block, returning to the start
sky_open: false
rtk: false
people_per_scan: 1
flags: {loop: true}
site: {}
free_areas:
- [0.5, 0.5, 39.5, 2.5]
- [0.5, 27.5, 39.5, 29.5]
- [0.5, 0.5, 2.5, 29.5]
- [37.5, 0.5, 39.5, 29.5]
setups:
- {x: 1.5, y: 1.5}
- {x: 6.833333333333333, y: 1.5, yaw_deg: 113.0}
- {x: 12.166666666666666, y: 1.5, yaw_deg: 226.0}
- {x: 17.5, y: 1.5, yaw_deg: 339.0}
- {x: 22.833333333333332, y: 1.5, yaw_deg: 92.0}
- {x: 28.166666666666668, y: 1.5, yaw_deg: 205.0}
- {x: 33.5, y: 1.5, yaw_deg: 318.0}
- {x: 38.5, y: 1.8333333333333357, yaw_deg: 71.0}
- {x: 38.5, y: 7.166666666666664, yaw_deg: 184.0}
- {x: 38.5, y: 12.5, yaw_deg: 297.0}
- {x: 38.5, y: 17.833333333333336, yaw_deg: 50.0}
- {x: 38.5, y: 23.166666666666664, yaw_deg: 163.0}
- {x: 38.5, y: 28.5, yaw_deg: 276.0}
- {x: 33.16666666666667, y: 28.5, yaw_deg: 29.0}
- {x: 27.83333333333333, y: 28.5, yaw_deg: 142.0}
- {x: 22.5, y: 28.5, yaw_deg: 255.0}
- {x: 17.16666666666667, y: 28.5, yaw_deg: 8.0}
- {x: 11.833333333333329, y: 28.5, yaw_deg: 121.0}
- {x: 6.5, y: 28.5, yaw_deg: 234.0}
- {x: 1.5, y: 28.16666666666667, yaw_deg: 347.0}
- {x: 1.5, y: 22.83333333333333, yaw_deg: 100.0}
- {x: 1.5, y: 17.5, yaw_deg: 213.0}
- {x: 1.5, y: 12.166666666666671, yaw_deg: 326.0}
- {x: 1.5, y: 6.833333333333329, yaw_deg: 79.0}
- {x: 2.5, y: 1.8, yaw_deg: 200.0, note: 'loop closure: back at the start'}
control_points: []
primitives:
- {kind: plane, reflectance_db: -13.0, name: floor}
- kind: box
  center: [20.0, -0.125, 1.5]
  size: [40.5, 0.25, 3.0]
  reflectance_db: -7.0
  name: outer_s_pier_end
- kind: box
  center: [20.0, 30.125, 1.5]
  size: [40.5, 0.25, 3.0]
  reflectance_db: -7.0
  name: outer_n_pier_end
- kind: box
  center: [-0.125, 15.0, 1.5]
  size: [30.0, 0.25, 3.0]
  rpy_deg: [0.0, 0.0, 90.0]
  reflectance_db: -7.0
  name: outer_w_pier_end
- kind: box
  center: [40.125, 15.0, 1.5]
  size: [30.0, 0.25, 3.0]
  rpy_deg: [0.0, 0.0, 90.0]
  reflectance_db: -7.0
  name: outer_e_pier_end
- kind: box
  center: [20.0, 15.0, 1.5]
  size: [34.0, 24.0, 3.0]
  reflectance_db: -6.0
  name: core
- kind: box
  center: [20.0, 15.0, 3.1]
  size: [40.5, 30.5, 0.2]
  reflectance_db: -6.0
  name: ceiling
- kind: box
  center: [12.32542, 29.65, 1.1]
  size: [1.063463, 0.53326, 2.2]
  reflectance_db: -9.407104444757216
  name: item0
- kind: box
  center: [39.65, 24.370235, 1.1]
  size: [1.410061, 0.307976, 2.2]
  rpy_deg: [0.0, 0.0, 90.0]
  reflectance_db: -12.753023998445896
  name: item1
- kind: box
  center: [0.35, 3.694009, 0.9]
  size: [0.406189, 0.549186, 1.8]
  rpy_deg: [0.0, 0.0, 90.0]
  reflectance_db: -6.200373068565893
  name: item2
- kind: box
  center: [13.361726, 29.65, 1.1]
  size: [1.175867, 0.389754, 2.2]
  reflectance_db: -9.111018205491016
  name: item3
- kind: box
  center: [39.65, 22.347364, 0.45]
  size: [1.486515, 0.595872, 0.9]
  rpy_deg: [0.0, 0.0, 90.0]
  reflectance_db: -7.4056491960398905
  name: item4
- kind: box
  center: [39.65, 20.41338, 1.1]
  size: [1.009947, 0.576971, 2.2]
  rpy_deg: [0.0, 0.0, 90.0]
  reflectance_db: -16.923230641748248
  name: item5
- kind: box
  center: [0.35, 17.754413, 0.9]
  size: [0.925503, 0.537857, 1.8]
  rpy_deg: [0.0, 0.0, 90.0]
  reflectance_db: -15.658963278251441
  name: item6
- kind: box
  center: [6.554663, 29.65, 0.45]
  size: [1.45906, 0.339832, 0.9]
  reflectance_db: -15.286820071641944
  name: item7
- kind: box
  center: [24.443179, 0.35, 0.9]
  size: [1.260306, 0.323595, 1.8]
  reflectance_db: -6.825150562283579
  name: item8
- kind: box
  center: [0.35, 10.345067, 1.1]
  size: [0.608265, 0.478786, 2.2]
  rpy_deg: [0.0, 0.0, 90.0]
  reflectance_db: -10.863729278862124
  name: item9
- kind: box
  center: [39.65, 6.404213, 0.45]
  size: [1.243114, 0.501803, 0.9]
  rpy_deg: [0.0, 0.0, 90.0]
  reflectance_db: -8.397007791209028
  name: item10
- kind: box
  center: [0.35, 20.803422, 0.45]
  size: [0.482065, 0.302201, 0.9]
  rpy_deg: [0.0, 0.0, 90.0]
  reflectance_db: -15.846785691718877
  name: item11
- kind: box
  center: [0.35, 16.041806, 1.1]
  size: [1.078376, 0.477758, 2.2]
  rpy_deg: [0.0, 0.0, 90.0]
  reflectance_db: -10.369402446139574
  name: item12
- kind: box
  center: [27.94172, 29.65, 0.45]
  size: [0.416133, 0.413166, 0.9]
  reflectance_db: -17.34403319128116
  name: item13
- kind: box
  center: [34.56516, 0.35, 0.45]
  size: [1.0628, 0.537279, 0.9]
  reflectance_db: -10.731363682378957
  name: item14
- kind: box
  center: [39.65, 22.669113, 0.9]
  size: [1.085465, 0.453094, 1.8]
  rpy_deg: [0.0, 0.0, 90.0]
  reflectance_db: -11.32148532414523
  name: item15
- kind: box
  center: [14.312939, 29.65, 0.9]
  size: [1.134535, 0.42206, 1.8]
  reflectance_db: -10.145792243813757
  name: item16
- kind: box
  center: [39.65, 21.45929, 0.9]
  size: [1.162367, 0.311834, 1.8]
  rpy_deg: [0.0, 0.0, 90.0]
  reflectance_db: -8.614126614312369
  name: item17
- kind: box
  center: [39.65, 10.606799, 1.1]
  size: [1.206223, 0.553589, 2.2]
  rpy_deg: [0.0, 0.0, 90.0]
  reflectance_db: -12.01430874043173
  name: item18
- kind: box
  center: [39.65, 21.017952, 0.45]
  size: [1.322557, 0.39346, 0.9]
  rpy_deg: [0.0, 0.0, 90.0]
  reflectance_db: -15.377356029625407
  name: item19
- kind: box
  center: [20.582235, 29.65, 1.1]
  size: [0.416521, 0.358692, 2.2]
  reflectance_db: -15.39189752326688
  name: item20
- kind: box
  center: [39.65, 16.534847, 0.9]
  size: [0.968759, 0.402316, 1.8]
  rpy_deg: [0.0, 0.0, 90.0]
  reflectance_db: -13.291299686830136
  name: item21
- kind: box
  center: [22.478756, 0.35, 0.9]
  size: [1.021537, 0.514636, 1.8]
  reflectance_db: -6.0698536646390355
  name: item22
- kind: box
  center: [39.65, 14.754335, 1.1]
  size: [1.474717, 0.337531, 2.2]
  rpy_deg: [0.0, 0.0, 90.0]
  reflectance_db: -6.567781599807677
  name: item23
- kind: box
  center: [19.401975, 29.65, 0.9]
  size: [1.334, 0.48264, 1.8]
  reflectance_db: -8.140801637081058
  name: item24
- kind: box
  center: [21.930268, 0.35, 0.9]
  size: [1.113718, 0.370874, 1.8]
  reflectance_db: -8.833977999030934
  name: item25
- kind: box
  center: [0.35, 5.462382, 0.45]
  size: [0.69653, 0.542977, 0.9]
  rpy_deg: [0.0, 0.0, 90.0]
  reflectance_db: -12.293773669321084
  name: item26
- kind: box
  center: [0.35, 7.141702, 0.45]
  size: [1.019884, 0.318263, 0.9]
  rpy_deg: [0.0, 0.0, 90.0]
  reflectance_db: -14.206913589689455
  name: item27
- kind: box
  center: [0.35, 19.927436, 0.45]
  size: [0.559556, 0.411122, 0.9]
  rpy_deg: [0.0, 0.0, 90.0]
  reflectance_db: -12.606693636797509
  name: item28
- kind: box
  center: [16.544216, 29.65, 1.1]
  size: [0.549589, 0.42646, 2.2]
  reflectance_db: -13.54242618852927
  name: item29
- kind: box
  center: [39.65, 5.249945, 0.9]
  size: [0.864547, 0.496217, 1.8]
  rpy_deg: [0.0, 0.0, 90.0]
  reflectance_db: -13.078654186940962
  name: item30
- kind: box
  center: [15.092893, 0.35, 1.1]
  size: [1.360237, 0.399986, 2.2]
  reflectance_db: -13.202485829867712
  name: item31
- kind: box
  center: [21.396972, 29.65, 1.1]
  size: [1.424878, 0.565742, 2.2]
  reflectance_db: -14.585454971139907
  name: item32
- kind: box
  center: [0.35, 18.775232, 0.45]
  size: [1.272031, 0.333575, 0.9]
  rpy_deg: [0.0, 0.0, 90.0]
  reflectance_db: -7.126242329995463
  name: item33
- kind: box
  center: [39.65, 5.722343, 0.9]
  size: [0.69183, 0.539517, 1.8]
  rpy_deg: [0.0, 0.0, 90.0]
  reflectance_db: -14.929150083929926
  name: item34
- kind: box
  center: [23.496369, 0.35, 0.45]
  size: [1.404069, 0.393986, 0.9]
  reflectance_db: -11.871993240484866
  name: item35
- kind: box
  center: [0.35, 26.500269, 0.9]
  size: [1.34998, 0.446421, 1.8]
  rpy_deg: [0.0, 0.0, 90.0]
  reflectance_db: -6.250255847679597
  name: item36
- kind: box
  center: [17.033769, 29.65, 0.45]
  size: [1.020739, 0.530971, 0.9]
  reflectance_db: -9.552374715160727
  name: item37
- kind: box
  center: [35.780038, 29.65, 0.9]
  size: [1.479982, 0.555369, 1.8]
  reflectance_db: -12.545838806167364
  name: item38
- kind: box
  center: [11.59979, 0.35, 1.1]
  size: [0.59015, 0.322695, 2.2]
  reflectance_db: -8.378877940225983
  name: item39
