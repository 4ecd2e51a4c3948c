"""The camera commands: `pantomap calibrate` (lenses, rigs, the world frame, the performer's
markers), `pantomap triangulate` and `pantomap record`."""
