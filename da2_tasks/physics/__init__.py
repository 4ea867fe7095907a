"""Physics labels: force-optimised payloads per pair and simulated dual-gripper lifts, checking the
paper's geometric measures against forces and a simulator. Heavy dependencies (the conic
solver, MuJoCo) are imported inside the functions that need them."""
