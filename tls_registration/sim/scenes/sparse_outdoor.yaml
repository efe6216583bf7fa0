name: sparse_outdoor
description: Open ground (80 x 60 m) with scattered tree trunks, poles, boulders and a bench; open sky, setups about 10 m
  apart along a path.
sky_open: true
rtk: true
people_per_scan: 0
flags: {}
site: {}
free_areas:
- [-45.0, -30.0, 45.0, 30.0]
setups:
- {x: -40.0, y: -2.28636313317906}
- {x: -30.0, y: -4.546487134128409, yaw_deg: 71.0}
- {x: -20.0, y: -4.859689506816563, yaw_deg: 142.0}
- {x: -10.0, y: -3.091849015348685, yaw_deg: 213.0}
- {x: 0.0, y: 0.0, yaw_deg: 284.0}
- {x: 10.0, y: 3.091849015348685, yaw_deg: 355.0}
- {x: 20.0, y: 4.859689506816563, yaw_deg: 66.0}
- {x: 30.0, y: 4.546487134128409, yaw_deg: 137.0}
- {x: 40.0, y: 2.28636313317906, yaw_deg: 208.0}
control_points: []
primitives:
- {kind: plane, reflectance_db: -12.0, name: grass}
- kind: cylinder
  center: [-37.291575, -15.79137, 0.0]
  radius: 0.34435685025779117
  height: 5.328648144257471
  reflectance_db: -11.0
  name: tree0
- kind: cylinder
  center: [-36.528422, -4.012384, 0.0]
  radius: 0.2541343634794335
  height: 3.6389556585483143
  reflectance_db: -11.0
  name: tree1
- kind: cylinder
  center: [21.111944, -23.179679, 0.0]
  radius: 0.2295438933387854
  height: 5.066960730485455
  reflectance_db: -11.0
  name: tree2
- kind: cylinder
  center: [-6.243478, 5.207914, 0.0]
  radius: 0.3265945804418049
  height: 6.825069019344394
  reflectance_db: -11.0
  name: tree3
- kind: cylinder
  center: [-19.421895, 8.912832, 0.0]
  radius: 0.31494047906764355
  height: 4.170882996049949
  reflectance_db: -11.0
  name: tree4
- kind: cylinder
  center: [-44.865892, 28.407616, 0.0]
  radius: 0.2035523424447252
  height: 4.255944008137347
  reflectance_db: -11.0
  name: tree5
- kind: cylinder
  center: [35.253996, 5.109776, 0.0]
  radius: 0.2519667062509128
  height: 6.093108038595266
  reflectance_db: -11.0
  name: tree6
- kind: cylinder
  center: [-42.268859, 12.417906, 0.0]
  radius: 0.22478827337397184
  height: 3.3634108540170313
  reflectance_db: -11.0
  name: tree7
- kind: cylinder
  center: [14.445006, 25.887831, 0.0]
  radius: 0.17801352706268037
  height: 5.520360799141372
  reflectance_db: -11.0
  name: tree8
- kind: cylinder
  center: [-18.165322, 14.505401, 0.0]
  radius: 0.32220614627979294
  height: 3.874861698275218
  reflectance_db: -11.0
  name: tree9
- kind: cylinder
  center: [29.689819, 9.459133, 0.0]
  radius: 0.3111836942008981
  height: 6.2803030006821405
  reflectance_db: -11.0
  name: tree10
- kind: cylinder
  center: [-6.428439, 15.522328, 0.0]
  radius: 0.3659744517065511
  height: 3.4092796876882976
  reflectance_db: -11.0
  name: tree11
- kind: cylinder
  center: [31.47915, -6.36436, 0.0]
  radius: 0.254311498583437
  height: 3.585338279032794
  reflectance_db: -11.0
  name: tree12
- kind: cylinder
  center: [17.858371, -12.481283, 0.0]
  radius: 0.36391896194220497
  height: 4.101497507792308
  reflectance_db: -11.0
  name: tree13
- kind: cylinder
  center: [5.562875, -6.020627, 0.0]
  radius: 0.29161465773268297
  height: 3.786556959088495
  reflectance_db: -11.0
  name: tree14
- kind: cylinder
  center: [-28.774121, 14.811623, 0.0]
  radius: 0.3306225571433977
  height: 5.2679114978116495
  reflectance_db: -11.0
  name: tree15
- kind: cylinder
  center: [37.897171, -17.653497, 0.0]
  radius: 0.35825231488566245
  height: 3.675949245308345
  reflectance_db: -11.0
  name: tree16
- kind: cylinder
  center: [41.792195, 7.421564, 0.0]
  radius: 0.28992746064280417
  height: 6.882235052530495
  reflectance_db: -11.0
  name: tree17
- kind: cylinder
  center: [25.832944, 17.395049, 0.0]
  radius: 0.13514625220387028
  height: 4.477145224377679
  reflectance_db: -11.0
  name: tree18
- kind: cylinder
  center: [-37.359471, -18.388345, 0.0]
  radius: 0.17988275739380122
  height: 6.434567728663618
  reflectance_db: -11.0
  name: tree19
- kind: cylinder
  center: [-33.592052, -12.194534, 0.0]
  radius: 0.25799715409881313
  height: 6.397841644758147
  reflectance_db: -11.0
  name: tree20
- kind: cylinder
  center: [41.870828, 12.488686, 0.0]
  radius: 0.17983242144055347
  height: 5.179930725832016
  reflectance_db: -11.0
  name: tree21
- kind: cylinder
  center: [18.536314, -26.887048, 0.0]
  radius: 0.31036756682274
  height: 4.473127340556324
  reflectance_db: -11.0
  name: tree22
- kind: cylinder
  center: [8.073026, 10.171997, 0.0]
  radius: 0.307355698920862
  height: 5.092199102103425
  reflectance_db: -11.0
  name: tree23
- kind: cylinder
  center: [4.926369, -18.111017, 0.0]
  radius: 0.2586524696299126
  height: 3.5016378905810126
  reflectance_db: -11.0
  name: tree24
- kind: cylinder
  center: [-1.73277, 2.174696, 0.0]
  radius: 0.3367493485668892
  height: 4.5746591719767435
  reflectance_db: -11.0
  name: tree25
- kind: cylinder
  center: [-43.235962, 1.664996, 0.0]
  radius: 0.1774650978860246
  height: 5.965030092777475
  reflectance_db: -11.0
  name: tree26
- kind: cylinder
  center: [-10.017249, -7.17161, 0.0]
  radius: 0.3746472823354032
  height: 4.571881775820836
  reflectance_db: -11.0
  name: tree27
- kind: cylinder
  center: [-13.603358, -9.118816, 0.0]
  radius: 0.25461435968472296
  height: 3.373168435005655
  reflectance_db: -11.0
  name: tree28
- kind: cylinder
  center: [4.207267, 25.285648, 0.0]
  radius: 0.2776181781663263
  height: 5.975640829402188
  reflectance_db: -11.0
  name: tree29
- kind: cylinder
  center: [40.24266, 20.526923, 0.0]
  radius: 0.05
  height: 2.5
  reflectance_db: -6.0
  steel: true
  name: pole0
- kind: cylinder
  center: [21.960571, 18.789824, 0.0]
  radius: 0.05
  height: 2.5
  reflectance_db: -6.0
  steel: true
  name: pole1
- kind: cylinder
  center: [28.812514, -14.774688, 0.0]
  radius: 0.05
  height: 2.5
  reflectance_db: -6.0
  steel: true
  name: pole2
- kind: cylinder
  center: [-1.623326, -9.436995, 0.0]
  radius: 0.05
  height: 2.5
  reflectance_db: -6.0
  steel: true
  name: pole3
- kind: cylinder
  center: [-21.444004, 4.293095, 0.0]
  radius: 0.05
  height: 2.5
  reflectance_db: -6.0
  steel: true
  name: pole4
- kind: cylinder
  center: [-16.390267, 7.119393, 0.0]
  radius: 0.05
  height: 2.5
  reflectance_db: -6.0
  steel: true
  name: pole5
- kind: cylinder
  center: [7.417488, -23.736062, 0.0]
  radius: 0.05
  height: 2.5
  reflectance_db: -6.0
  steel: true
  name: pole6
- kind: cylinder
  center: [-5.182411, -6.608708, 0.0]
  radius: 0.05
  height: 2.5
  reflectance_db: -6.0
  steel: true
  name: pole7
- kind: sphere
  center: [18.598717, -24.712029, 0.150412]
  radius: 0.5013749034759983
  reflectance_db: -10.0
  name: boulder0
- kind: sphere
  center: [1.133771, -5.724376, 0.239762]
  radius: 0.7992080081090316
  reflectance_db: -10.0
  name: boulder1
- kind: sphere
  center: [-15.042898, -18.166874, 0.287732]
  radius: 0.9591072539585171
  reflectance_db: -10.0
  name: boulder2
- kind: sphere
  center: [-23.049316, -21.176142, 0.170381]
  radius: 0.567936492590928
  reflectance_db: -10.0
  name: boulder3
- kind: sphere
  center: [-14.424806, -16.49304, 0.216537]
  radius: 0.7217898706383484
  reflectance_db: -10.0
  name: boulder4
- kind: box
  center: [3.0, 9.0, 0.45]
  size: [1.8, 0.5, 0.9]
  rpy_deg: [0.0, 0.0, 20.0]
  reflectance_db: -11.0
  name: bench
