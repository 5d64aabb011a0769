"""The lab's relay: mocap sources (mocap, pcapng_source, replay), the relay loop that sends each
robot only its own measurement (relay) and its input guard (guard), the relay config
(packconfig), recording and replay. Imports host.natnet, host.fleet, host.args, sim_harness and
shared_algo; never host.standin or host.cli."""
