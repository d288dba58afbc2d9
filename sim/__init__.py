"""sim: the MuJoCo eye, the tool, the microscope and the ground truth (docs/ARCHITECTURE.md)."""
