"""The per-agent algorithm and the wire format, run unchanged on the robots (MicroPython), in the
simulator and in the relay. Imports nothing of the project but itself; no dependency that
MicroPython lacks."""
