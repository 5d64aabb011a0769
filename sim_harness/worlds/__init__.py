"""The worlds a simulated pack lives in: the kinematic 6-PPSS model (kinematics: Eq. 3-5, the
constraint manifold; cspace: its singular postures and maps), its statics (statics: rod forces,
tipping and sliding margins; bodies: the physical parameters) and the MuJoCo world (mujoco_model,
needs the `physics` extra). Imports shared_algo, numpy and mujoco only."""
