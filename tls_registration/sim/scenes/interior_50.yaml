# a chain of rooms for 50 setups (generated)
generator: scaled_interior
params: {n_setups: 50}
