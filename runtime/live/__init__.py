"""`pantomap live` and `pantomap demo`: the live loop (source, solver, sinks), the labeller
following the solved body, and what the loop reports."""
