"""The training half of swarm_mj: what drives the algorithms of swarm_mj.rl — the learner interface the
loop calls, the pool writer, configs and presets, checkpoints, DAgger, Ray workers and sweeps."""
