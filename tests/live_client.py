"""A Foxglove WebSocket client for the tests and tools/bench_relay.py, on loopback:

    c = Client(port); c.subscribe("/tf", "/pack/tilt"); c.json("/tf")    # reads in a thread
    quiet = SilentClient(port)       # subscribes to every channel, then reads nothing
    quiet.vanish()                   # gone without a close (a reset)
    scene_entities(payload)          # a foxglove.SceneUpdate (protobuf), decoded by hand

Data frames are binary: opcode 1, u32 subscription id, u64 log time (little-endian), payload.
"""
import base64
import json
import os
import socket
import struct
import threading

import waiting

SUB = "foxglove.sdk.v1"


class Client:
    """A Foxglove WebSocket client (subprotocol foxglove.sdk.v1) reading in a thread of its own:
    server info, channels, and every data frame as (topic, log time, payload bytes)."""

    def __init__(self, port):
        import websockets  # noqa: PLC0415  (the test extra)
        from websockets.sync.client import connect  # noqa: PLC0415
        self._closed_error = websockets.exceptions.ConnectionClosed
        self.ws = connect("ws://127.0.0.1:%d" % port, subprotocols=[SUB], open_timeout=10, max_size=None)
        self.info, self.channels, self.subs = None, {}, {}
        self.data = []  # (topic, log_time, payload)
        self.closed = False
        self.lock = threading.Lock()
        self.thread = threading.Thread(target=self._read, daemon=True)
        self.thread.start()

    def _read(self):
        try:
            while True:
                msg = self.ws.recv()
                if isinstance(msg, str):
                    m = json.loads(msg)
                    if m["op"] == "serverInfo":
                        self.info = m
                    elif m["op"] == "advertise":
                        with self.lock:
                            self.channels.update({c["topic"]: c for c in m["channels"]})
                    continue
                opcode = msg[0]
                assert opcode == 1, "binary opcode %d" % opcode  # message data
                sub, log_time = struct.unpack_from("<IQ", msg, 1)
                self.data.append((self.subs[sub], log_time, bytes(msg[13:])))
        except self._closed_error:
            pass
        finally:
            self.closed = True

    def subscribe(self, *topics):
        waiting.wait_until(lambda: all(t in self.channels for t in topics), 10, "the channels %s" % (topics,))
        subs = []
        for t in topics:
            sid = len(self.subs) + 1
            self.subs[sid] = t
            subs.append({"id": sid, "channelId": self.channels[t]["id"]})
        self.ws.send(json.dumps({"op": "subscribe", "subscriptions": subs}))

    def json(self, topic):
        return [(t, json.loads(p)) for top, t, p in list(self.data) if top == topic]

    def close(self):
        self.ws.close()
        self.thread.join(10)


class SilentClient:
    """A client that subscribes to every channel and then reads nothing (a raw socket with a
    small receive buffer: the server's sends back up at once); vanish() drops it without a
    close (a reset)."""

    def __init__(self, port):
        s = socket.socket()
        s.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 4096)
        s.settimeout(10)
        s.connect(("127.0.0.1", port))
        key = base64.b64encode(os.urandom(16)).decode()
        s.sendall(("GET / HTTP/1.1\r\nHost: 127.0.0.1:%d\r\nUpgrade: websocket\r\nConnection: Upgrade\r\n"
                   "Sec-WebSocket-Key: %s\r\nSec-WebSocket-Version: 13\r\nSec-WebSocket-Protocol: %s\r\n\r\n"
                   % (port, key, SUB)).encode())
        self.sock, self.buf = s, b""
        while b"\r\n\r\n" not in self.buf:
            self.buf += s.recv(4096)
        head, self.buf = self.buf.split(b"\r\n\r\n", 1)
        assert head.startswith(b"HTTP/1.1 101"), head
        channels = {}
        while not channels:  # read text frames until the channels are advertised
            m = json.loads(self._frame())
            if m["op"] == "advertise":
                channels = {c["topic"]: c["id"] for c in m["channels"]}
        self.topics = sorted(channels)
        self._send(json.dumps({"op": "subscribe", "subscriptions": [
            {"id": k + 1, "channelId": channels[t]} for k, t in enumerate(self.topics)]}).encode())

    def _need(self, n):
        while len(self.buf) < n:
            self.buf += self.sock.recv(4096)

    def _frame(self):
        self._need(2)
        n = self.buf[1] & 0x7F
        at = 2
        if n == 126:
            self._need(4)
            n, at = struct.unpack_from(">H", self.buf, 2)[0], 4
        elif n == 127:
            self._need(10)
            n, at = struct.unpack_from(">Q", self.buf, 2)[0], 10
        self._need(at + n)
        out, self.buf = self.buf[at:at + n], self.buf[at + n:]
        return out

    def _send(self, payload):
        mask = os.urandom(4)
        n = len(payload)
        head = bytes([0x81]) + (bytes([0x80 | n]) if n < 126 else bytes([0x80 | 126]) + struct.pack(">H", n))
        self.sock.sendall(head + mask + bytes(b ^ mask[i % 4] for i, b in enumerate(payload)))

    def vanish(self):
        self.sock.setsockopt(socket.SOL_SOCKET, socket.SO_LINGER, struct.pack("ii", 1, 0))
        self.sock.close()

    close = vanish


# ---- protobuf, as far as the scene needs ------------------------------------------------------------
def pb_fields(data):
    """{field number: [values]} of one protobuf message: varints as int, 64-bit as double,
    length-delimited as bytes."""
    out, i = {}, 0
    while i < len(data):
        key, i = _varint(data, i)
        num, kind = key >> 3, key & 7
        if kind == 0:
            v, i = _varint(data, i)
        elif kind == 1:
            v, i = struct.unpack_from("<d", data, i)[0], i + 8
        elif kind == 2:
            n, i = _varint(data, i)
            v, i = data[i:i + n], i + n
        elif kind == 5:
            v, i = struct.unpack_from("<f", data, i)[0], i + 4
        else:
            raise AssertionError("wire type %d" % kind)
        out.setdefault(num, []).append(v)
    return out


def _varint(data, i):
    v = shift = 0
    while True:
        b = data[i]
        i += 1
        v |= (b & 0x7F) << shift
        shift += 7
        if not b & 0x80:
            return v, i


def scene_entities(payload):
    """foxglove.SceneUpdate (protobuf) -> {entity id: its fields}."""
    return {pb_fields(e)[3][0].decode(): pb_fields(e) for e in pb_fields(payload).get(2, [])}


def cylinder(entity):
    """(x, y, (r, g, b, a)) of an entity's first cylinder."""
    c = pb_fields(entity[10][0])
    pos = pb_fields(pb_fields(c[1][0])[1][0])
    col = pb_fields(c[5][0])
    return pos.get(1, [0.0])[0], pos.get(2, [0.0])[0], tuple(col.get(k, [0.0])[0] for k in (1, 2, 3, 4))
