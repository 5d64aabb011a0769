"""Everything that runs on the lab's PC, and the `pack` command (cli): NatNet (natnet), the relay
(relay), the robots' fleet tools (fleet), the stand-ins for the lab (standin), and the command's
shared flags and error (args) and study commands (studies_cli). May import sim_harness,
shared_algo and the robot's files in firmware; nothing imports host but tools and tests."""
