"""Offline synthesis against its baselines: key frames, key trajectories, priors from other
databases, the solver's speed and the foundation's."""
