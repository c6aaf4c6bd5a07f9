"""merrow.estimation."""
