"""The simulator as a library, usable without the lab: the scenarios and their runner, the
placements, route planning, metrics and the oracle controllers at this level; the worlds, studies
and figures in subpackages. Imports shared_algo only (never host, firmware or tools)."""
