"""Studies over many seeded runs: Monte Carlo (montecarlo), controllers side by side (compare),
the generated obstacle courses (courses), the speed of the simulator (bench), and the one
parallel map they share (parallel). Imports sim_harness and shared_algo only; no argument
parsing and no printing of reports (that is host/studies_cli.py)."""
