"""The live view: a Foxglove WebSocket server (the Foxglove SDK, PyPI `foxglove-sdk`) that shows a
running pack as it moves: channels.py defines every live channel once (topic, encoding,
schema, and the function that makes its message; the MCAP recording takes its /tf schema from
here too), server.py the server and its non-blocking publishing, feeds.py what `pack relay`,
`pack sim`, `pack hil` and `pack replay` hand it. docs/LIVE.md says how to open it in Foxglove.

May import host.natnet, host.args, sim_harness and shared_algo (and the SDK, only when a view
is started), never host.relay, host.standin or host.cli: those import this package and hand it
their objects (the relay, a simulator's pack) at run time."""
