# a long building for 1000 setups: two corridors, cross corridors every 24 m, side rooms; loops (generated)
generator: long_building
params: {n_setups: 1000}
