"""The offline commands: `pantomap train` (a model from motion capture) and `pantomap solve`
(synthesis from a constraint file), with the constraint file's parsers and `pantomap convert`."""
