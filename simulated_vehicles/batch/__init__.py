"""The batch engine: many episodes of the simulated world in one process, and the experiments built on it."""
