"""The operator's log: every pack command (arm, start, stop, estop, clear-estop) appends one JSON
line to $PACK_HOME/operator.jsonl (owner-only) saying when, from which tool and process, to
whom, and who acknowledged how; a running `pack relay` reads the new lines once a second, prints
them and puts them into its recording (topic /pack/operator), so the session's MCAP says who
pressed what and when. Nothing secret goes in: no key, no packet bytes.

A command never fails because of its log: a log that cannot be written is said on stderr."""

import json
import os
import socket
import sys
import time

from host.fleet import home

NAME = "operator.jsonl"
MAX_LINE = 64 * 1024  # a longer line is not one of ours: skipped
MAX_PER_POLL = 200


def path():
    return home.home() / NAME


def entry(command, acks, targets, broadcast, tool, ok):
    """The log's record of one command. acks: {robot id: Ack (result, ms, sends)}."""
    return {"wall_time_s": time.time(), "command": command, "tool": tool, "pid": os.getpid(),
            "host": socket.gethostname(), "targets": sorted(targets), "broadcast": broadcast,
            "acks": {str(rid): {"result": a.result, "ms": None if a.result is None else round(a.ms, 3),
                                "sends": a.sends} for rid, a in sorted(acks.items())},
            "acknowledged": sorted(rid for rid, a in acks.items() if a.result == "ok"),
            "ok": ok}


def append(record, where=None):
    """Append one record; False (and a line on stderr) if it cannot be written."""
    p = where or path()
    try:
        home.ensure_home()
        fd = os.open(str(p), os.O_WRONLY | os.O_APPEND | os.O_CREAT, 0o600)
        try:
            os.write(fd, (json.dumps(record, separators=(",", ":")) + "\n").encode())
        finally:
            os.close(fd)
        return True
    except Exception as e:  # noqa: BLE001  (an OSError, or the pack home refused): the command still counts
        print("pack: operator log %s: not written (%s)" % (p, getattr(e, "strerror", None) or e), file=sys.stderr)
        return False


class Tail:
    """The records appended to the log since this Tail was made (a relay's session)."""

    def __init__(self, where=None):
        self.path = str(where or path())
        try:
            self.offset = os.path.getsize(self.path)
        except OSError:
            self.offset = 0
        self.bad = 0

    def poll(self):
        """The complete new lines as records (at most MAX_PER_POLL; the rest next time)."""
        try:
            with open(self.path, "rb") as f:
                size = os.fstat(f.fileno()).st_size
                if size < self.offset:  # the log was truncated or replaced: read it from the start
                    self.offset = 0
                f.seek(self.offset)
                data = f.read(min(size - self.offset, MAX_PER_POLL * MAX_LINE))
        except OSError:
            return []
        out = []
        end = data.rfind(b"\n")
        if end < 0:
            return out
        for line in data[:end].split(b"\n")[:MAX_PER_POLL]:
            self.offset += len(line) + 1
            if len(line) > MAX_LINE:
                self.bad += 1
                continue
            try:
                rec = json.loads(line)
            except ValueError:
                self.bad += 1
                continue
            if isinstance(rec, dict) and isinstance(rec.get("command"), str):
                out.append(rec)
            else:
                self.bad += 1
        return out


def say(rec):
    """One line for the relay's console."""
    acked = rec.get("acknowledged") or []
    targets = rec.get("targets") or []
    silent = [t for t in targets if t not in acked]
    return "operator: %s from %s (pid %s on %s) to %s: acknowledged by %s%s" % (
        rec.get("command"), rec.get("tool"), rec.get("pid"), rec.get("host"),
        "robots " + " ".join(map(str, targets)) if targets else "no robot",
        " ".join(map(str, acked)) or "none",
        "; not by " + " ".join(map(str, silent)) if silent else "")
