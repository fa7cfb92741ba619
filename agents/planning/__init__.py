"""The masters' planners: the planning problem, the baselines and the trained-policy planner."""
