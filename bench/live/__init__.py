"""The live solver on held-out performers: accuracy against the yardstick, speed, starts,
what six markers can tell, a performer's style; and the live set-up those benchmarks share."""
