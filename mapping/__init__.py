"""merrow.mapping."""
