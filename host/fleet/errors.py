"""The one error family of the fleet tools; `pack` prints it as `pack: <command>: <line>`."""


class FleetError(Exception):
    """A user-facing failure: one line (or several, each printed as its own `pack:` line).

    FleetError("cannot open /dev/ttyUSB0", hint="plug the board in") reads
    "cannot open /dev/ttyUSB0 (plug the board in)"."""

    def __init__(self, message, hint=None):
        self.lines = message.splitlines() if isinstance(message, str) else list(message)
        if hint and self.lines:
            self.lines[-1] += " (%s)" % hint
        super().__init__("\n".join(self.lines))
