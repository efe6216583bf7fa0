# a chain of rooms for 200 setups (generated)
generator: scaled_interior
params: {n_setups: 200}
