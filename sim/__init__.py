"""merrow.sim."""
