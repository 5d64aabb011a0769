"""Stand-ins for the lab that drive the simulator through the lab's own parts: the fake Motive
server (fake_motive) and its world (motive_world), the simulator as a mocap source (sim_source)
and host-in-the-loop (hil). Imports host.relay, host.natnet, host.fleet, sim_harness and
shared_algo; never host.cli."""
