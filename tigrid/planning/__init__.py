"""The planning pipeline: STG, cone reachability, Eikonal front, trace, profile, planner."""
