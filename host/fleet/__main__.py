"""`python -m host.fleet COMMAND ...`: the `pack` command with the fleet commands in its table
(host/cli.py's own parser and error lines), also before host/cli.py lists them itself."""
import sys

from host import cli, fleet

for _name, _entry in fleet.COMMANDS.items():
    cli.COMMANDS.setdefault(_name, _entry)

if __name__ == "__main__":
    sys.exit(cli.main())
