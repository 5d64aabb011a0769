"""The worlds a simulated pack lives in: the kinematic 6-PPSS model (kinematics: Eq. 3-5, the
constraint manifold; cspace: its singular postures and maps), its statics (statics: rod forces,
tipping and sliding margins; bodies: the physical parameters), the MuJoCo world (mujoco_model,
needs the `physics` extra) and the open-loop check of one by the other (open_loop). Imports
shared_algo, numpy and mujoco only."""
