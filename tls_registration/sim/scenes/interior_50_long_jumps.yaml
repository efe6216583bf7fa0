# 50 setups, a doorway setup skipped every 5 rooms (too-long jumps, best-practice violation)
generator: scaled_interior
params: {n_setups: 50, long_jump_every: 5}
