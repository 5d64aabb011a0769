"""`pack discover` with real mDNS on the loopback interface: a python-zeroconf responder on
127.0.0.1 answers for pack-0.local .. pack-4.local (A records to 127.0.0.10..14, as stock
MicroPython answers for its own hostname), robots 0..4 are the real firmware on the MicroPython
unix port at those addresses, robot 5 is absent; the relay is advertised as _pack-relay._udp."""
import asyncio
import json
import os
import pathlib
import socket
import subprocess
import sys
import threading
import time

import pytest

from host.fleet import commands, discover, firmware, home, mdns, packfile
from shared_algo import wire

ROOT = pathlib.Path(__file__).resolve().parents[1]
LO = ["127.0.0.1"]
pytestmark = pytest.mark.usefixtures("micropython")  # missing: fails (tests/needs.py)
from host.fleet import soak  # noqa: E402
ADDR = ["127.0.0.%d" % (10 + i) for i in range(6)]


class Responder:
    """mDNS answers for pack-<id>.local on 127.0.0.1 (zeroconf's registry, in its own loop)."""

    def __init__(self, ids, port):
        from zeroconf import IPVersion, ServiceInfo
        from zeroconf.asyncio import AsyncZeroconf
        self.loop = asyncio.new_event_loop()
        self.thread = threading.Thread(target=self.loop.run_forever, daemon=True)
        self.thread.start()

        async def up():
            azc = AsyncZeroconf(interfaces=LO, ip_version=IPVersion.V4Only)
            infos = [ServiceInfo("_pack-test._udp.local.", "pack-%d._pack-test._udp.local." % i,
                                 port=port, addresses=[socket.inet_aton(ADDR[i])],
                                 server=mdns.hostname(i)) for i in ids]
            done = await asyncio.gather(*(azc.async_register_service(
                i, cooperating_responders=True) for i in infos))
            await asyncio.gather(*done)
            return azc

        self.azc = asyncio.run_coroutine_threadsafe(up(), self.loop).result(30)

    def close(self):
        asyncio.run_coroutine_threadsafe(self.azc.async_close(), self.loop).result(10)
        self.loop.call_soon_threadsafe(self.loop.stop)
        self.thread.join(timeout=5)


class UnicastThief:
    """One more mDNS socket on 127.0.0.1:5353, as a lab PC has (the relay's own advertisement,
    avahi, another zeroconf), that takes every unicast datagram sent to 127.0.0.1:5353. Linux
    gives such a datagram to one socket of the port's SO_REUSEPORT group, picked by a hash of the
    addresses that changes with each boot and with the group's size; a classic BPF program on
    the group (SO_ATTACH_REUSEPORT_CBPF) picks this one instead, so the test does not hang on
    the hash of the day."""

    SO_ATTACH_REUSEPORT_CBPF, SO_DETACH_REUSEPORT_BPF = 51, 68

    def __init__(self):
        import ctypes
        import struct
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        self.sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEPORT, 1)
        self.sock.bind(("127.0.0.1", 5353))
        self.sock.settimeout(0.05)
        probe = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        try:
            for k in range(32):  # this socket's place in the group: the one that gets the probe
                prog = ctypes.create_string_buffer(struct.pack("HBBI", 0x06, 0, 0, k))  # ret k
                try:
                    self.sock.setsockopt(socket.SOL_SOCKET, self.SO_ATTACH_REUSEPORT_CBPF,
                                         struct.pack("HP", 1, ctypes.addressof(prog)))
                except OSError as e:
                    self.close()
                    pytest.skip("no SO_ATTACH_REUSEPORT_CBPF here: %s" % e)
                probe.sendto(b"?", ("127.0.0.1", 5353))
                try:
                    if self.sock.recv(16) == b"?":
                        return
                except socket.timeout:
                    continue
        finally:
            probe.close()
        self.close()
        pytest.fail("could not steer 127.0.0.1:5353's unicast datagrams to one socket")

    def close(self):
        try:
            self.sock.setsockopt(socket.SOL_SOCKET, self.SO_DETACH_REUSEPORT_BPF, 0)
        except OSError:
            pass
        self.sock.close()


@pytest.fixture(scope="module")
def lan(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("lan")
    old = os.environ.get("PACK_HOME")
    os.environ["PACK_HOME"] = str(tmp / "home")
    key = home.create_key(home.ensure_home() / "key.hex")
    port = soak.free_port()
    (home.home() / "pack.toml").write_text(  # no addresses: found by name
        "[pack]\nport = %d\n" % port + "".join("[[robot]]\nid = %d\n" % i + (  # 4: deployed otherwise
            "params = { k1 = 0.2 }\n" if i == 4 else "") for i in range(6)))
    fws, resp = [], None
    try:
        fws = [soak.FirmwareProcess({"id": i, "port": port, "bind": ADDR[i]}, key=key)
               for i in range(5)]
        resp = Responder(range(5), port)
        yield port
    finally:
        if resp is not None:
            resp.close()
        for f in fws:
            f.close()
        if old is None:
            del os.environ["PACK_HOME"]
        else:
            os.environ["PACK_HOME"] = old


def test_discover_lists_the_robots_and_the_relay_and_keeps_them(lan):
    port = lan
    with mdns.register_relay(5810, name="lab-relay", interfaces=LO, properties={"mocap": "sim"}):
        r = subprocess.run([sys.executable, "-m", "host.cli", "discover", "--timeout-s", "1.5",
                            "--mdns-interface", "127.0.0.1"], cwd=ROOT, env=dict(os.environ),
                           capture_output=True, text=True, timeout=60)
    assert r.returncode == 0, r.stdout + r.stderr
    rows = r.stdout.splitlines()
    assert rows[0].split()[:5] == ["id", "name", "address", "ping", "state"]
    for i in range(5):
        row = rows[1 + i].split()
        assert row[:3] == [str(i), "pack-%d.local" % i, "%s:%d" % (ADDR[i], port)]
        # id name address "<ping> ms" state fw heap "<telemetry after the ping> ms" seen-by
        assert row[4] == "ms" and row[5] == "idle" and row[6] == "%d.%d.%d" % firmware.version() and int(row[7]) > 10000
        assert row[-4] == "ms" and row[-3] == "mDNS"
        assert float(row[8]) < 500.0, row  # answered with the ack, not at the next period
        # its config digest, against the pack file's: the pack file gives robot 4 a k1 it was
        # not deployed with
        want = packfile.digest(packfile.load(home.home() / "pack.toml"), i)
        assert (int(row[-2], 16) == want) == (i != 4), (row, "%08x" % want)
        assert row[-1] == ("DIFFERS" if i == 4 else "ok"), row
    said = [ln for ln in rows if ln.startswith("config: ")]
    assert len(said) == 1 and said[0].startswith("config: robot 4 reports config digest %s, firmware %d.%d.%d "
                                                 "(its deployed config); the pack file " % (
                                                     rows[5].split()[-2], *firmware.version())), said
    assert "`pack deploy --robot-id 4`" in said[0]
    assert rows[6].startswith("5   pack-5.local   -") and "no answer to mDNS" in rows[6]
    assert "relay lab-relay at 127.0.0.1:5810 (mocap=sim wire=%d)" % wire.VERSION in r.stdout
    assert "5 of 6 robots answered" in rows[-1]
    known = json.loads((home.home() / "known.json").read_text())["robots"]
    assert known == {str(i): {"host": ADDR[i], "port": port} for i in range(5)}

    # the pack commands now reach them by what discovery found
    lines = []
    with pytest.raises(Exception, match="robot 5 did not acknowledge"):
        commands.send("estop", out=lines.append)
    assert "acknowledged within 100 ms: 0 1 2 3 4 " in "\n".join(lines)
    commands.send("clear-estop", only=[0, 1, 2, 3, 4], out=[].append)


def test_relay_registration_comes_and_goes():
    reg = mdns.register_relay(5811, name="relay-b", interfaces=LO)
    try:
        found, relays = mdns.discover([], 1.0, LO)
        assert ("relay-b", "127.0.0.1", 5811, {"wire": str(wire.VERSION)}) in relays
    finally:
        reg.close()
    found, relays = mdns.discover([], 1.0, LO)
    assert not [r for r in relays if r[0] == "relay-b"]


def test_a_relay_is_found_while_another_socket_takes_the_unicast_answers():
    # the relay has just registered, so python-zeroconf answers a QU question by unicast to the
    # asker's address and port; on 5353 that reaches whichever socket of the port the kernel
    # picks (here always the thief's). Discovery asks from a port of its own instead.
    thief = UnicastThief()
    try:
        with mdns.register_relay(5812, name="relay-c", interfaces=LO):
            found, relays = mdns.discover([], 2.0, LO)
        assert ("relay-c", "127.0.0.1", 5812, {"wire": str(wire.VERSION)}) in relays
    finally:
        thief.close()


def test_discovery_ends_once_every_robot_and_a_relay_have_answered(lan):
    # a generous timeout costs nothing when everything answers: discovery waits for the answers,
    # not for a fixed browse, and ends RELAY_SETTLE_S after the last relay came
    with mdns.register_relay(5813, name="relay-d", interfaces=LO):
        t0 = time.monotonic()
        found, relays = mdns.discover(range(5), 10.0, LO)
        took = time.monotonic() - t0
    assert found == {i: ADDR[i] for i in range(5)}
    assert ("relay-d", "127.0.0.1", 5813) in [r[:3] for r in relays]
    assert took < 3.0, took  # about 0.1 s for the answers, then RELAY_SETTLE_S


def test_nothing_answers(lan, tmp_path):
    p = tmp_path / "pack.toml"
    p.write_text("[pack]\nport = 9\n[[robot]]\nid = 5\n")
    with pytest.raises(Exception, match="no robot answered"):
        discover.discover(str(p), 0.5, LO, out=[].append)


def test_robots_that_answer_but_send_no_telemetry_are_explained(tmp_path, monkeypatch):
    # older firmware sent a ping's telemetry to the relay driving the pack: discover's ping is
    # answered, the state and heap stay unknown, and the listing says why
    from types import SimpleNamespace
    monkeypatch.setenv("PACK_HOME", str(tmp_path / "home"))
    home.create_key(home.ensure_home() / "key.hex")
    (home.home() / "pack.toml").write_text(
        "[pack]\nport = 5800\n" + "".join('[[robot]]\nid = %d\naddress = "127.0.0.1"\n' % i for i in (0, 1)))

    class QuietLink:  # both answer the ping; neither sends telemetry here
        tel = {}

        def __init__(self, key, bind):
            pass

        def __enter__(self):
            return self

        def __exit__(self, *exc):
            return False

        def command(self, robots, op, **kw):
            return {r: SimpleNamespace(result="ok", ms=0.5) for r in robots}

        def telemetry(self, ids, wait_s):
            return {}

    monkeypatch.setattr(discover, "Link", QuietLink)
    monkeypatch.setattr(mdns, "discover", lambda ids, timeout_s, interfaces: ({}, []))
    lines = []
    discover.discover(timeout_s=0.1, out=lines.append)
    assert any(ln.startswith("0 ") and " ? " in ln for ln in lines), lines
    assert "robot(s) 0 1 answered but sent no telemetry here: firmware before 0.2 sends it to the " \
        "relay while one drives them (`pack deploy` brings 0.2), or it was lost" in lines, lines
