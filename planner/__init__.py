"""merrow.planner."""
