"""The worlds a simulated pack lives in: the kinematic 6-PPSS model (kinematics: Eq. 3-5, the
constraint manifold; cspace: its singular postures and maps). A physical world goes beside it.
Imports shared_algo only."""
