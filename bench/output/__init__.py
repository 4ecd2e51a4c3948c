"""What the outputs cost: the sinks, VMC latency, the viewer."""
