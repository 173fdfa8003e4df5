"""Studies: benchmarks and scaling of the solvers and the planner."""
