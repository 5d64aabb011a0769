"""The paper's figures and their numbers (paper: `pack figures`), the configuration-space maps
(maps), the theory plots (theory) and a run's plots (plots), drawn with matplotlib. Imports
sim_harness and shared_algo only."""
