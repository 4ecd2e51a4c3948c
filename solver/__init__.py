"""Pure computation: rotations, kinematics, the statistical dynamic model and its optimiser.

Nothing in this package reads or writes files except `solver.model_file` (the model format).
"""
