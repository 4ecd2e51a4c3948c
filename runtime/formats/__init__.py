"""One module per motion file format. Each converts to the world convention at its boundary
and raises `solver.errors.InputError` (naming the file and line or frame) for bad input."""
