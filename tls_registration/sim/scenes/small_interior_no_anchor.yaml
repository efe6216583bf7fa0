# dead end without returning to an anchor position (best-practice violation)
generator: small_interior
params: {violate_dead_end: true}
