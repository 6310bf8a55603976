"""The finishes: methods that take up a nearly converged SCP iterate and end the solve (KKT Newton,
single and multiple shooting on the PMP conditions), behind one interface."""
