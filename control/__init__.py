"""merrow.control: vehicle model, thruster allocation, trajectories and controllers."""
