"""The robots the tools know how to reach: the pack file's addresses first, then what
`pack discover` found last (known.json in the pack home).

    robots, missing = known(pack_path=None, only=None) -> {id: (host, port)}, [ids without one]
"""
import json
import time

from host.fleet import home, packfile
from host.fleet.errors import FleetError


def pack_path(path=None):
    p = path or home.home() / "pack.toml"
    if not path and not p.exists():
        raise FleetError("no pack file given and none provisioned at %s" % p,
                         hint="pass --pack pack.toml, or run `pack provision` first")
    return str(p)


def load_found():
    try:
        with open(home.home() / "known.json") as f:
            doc = json.load(f)
        return {int(k): (v["host"], int(v["port"])) for k, v in doc.get("robots", {}).items()}
    except (OSError, ValueError, KeyError, TypeError, AttributeError):
        return {}


def save_found(found):
    """found: {id: (host, port)} -> known.json (merged with what was there)."""
    h = home.ensure_home()
    all_ = load_found()
    all_.update(found)
    doc = {"written": time.strftime("%Y-%m-%dT%H:%M:%S%z"),
           "robots": {str(k): {"host": v[0], "port": v[1]} for k, v in sorted(all_.items())}}
    home.write_secret(h / "known.json", json.dumps(doc, indent=1) + "\n")


def known(path=None, only=None):
    pack = packfile.load(pack_path(path))
    found = load_found()
    ids = pack.ids()
    if only is not None:
        for rid in only:
            pack.robot(rid)  # error if not in the pack
        ids = [i for i in ids if i in only]
    robots, missing = {}, []
    for rid in ids:
        addr = pack.robot(rid)["address"] or found.get(rid)
        if addr:
            robots[rid] = addr
        else:
            missing.append(rid)
    return pack, robots, missing
