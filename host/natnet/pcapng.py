"""A small pcapng reader: UDP datagrams out of a capture file.

Reads the blocks a capture of NatNet traffic needs: section header (either byte
order, several sections allowed), interface description (link type and
timestamp resolution) and enhanced / simple packet blocks; every other block is
skipped. Link layers: Ethernet (with 802.1Q tags), Linux cooked (SLL), BSD
loopback and raw IP. Network layer: IPv4 only, with fragment reassembly; then
UDP. Standard library only.

    for pkt in read_udp("traffic.pcapng"):
        pkt.timestamp, pkt.src_ip, pkt.src_port, pkt.dst_ip, pkt.dst_port, pkt.payload
"""

import struct
from typing import Iterator, NamedTuple

__all__ = ["PcapngError", "UdpDatagram", "read_udp", "iter_udp", "iter_packets"]

_SHB = 0x0A0D0D0A
_IDB = 0x00000001
_SPB = 0x00000003
_EPB = 0x00000006
_BYTE_ORDER_MAGIC = 0x1A2B3C4D

LINKTYPE_NULL = 0
LINKTYPE_ETHERNET = 1
LINKTYPE_RAW = 101
LINKTYPE_LINUX_SLL = 113
LINKTYPE_IPV4 = 228


class PcapngError(Exception):
    """The file is not a well-formed pcapng capture."""


class UdpDatagram(NamedTuple):
    timestamp: float  # seconds since the epoch, as the capture recorded it
    src_ip: str
    src_port: int
    dst_ip: str
    dst_port: int
    payload: bytes


class _Interface:
    __slots__ = ("linktype", "ts_unit")

    def __init__(self, linktype: int, ts_unit: float):
        self.linktype = linktype
        self.ts_unit = ts_unit


def _tsresol(options: bytes, endian: str) -> float:
    """Seconds per timestamp tick from an IDB's options (if_tsresol, code 9)."""
    pos = 0
    while pos + 4 <= len(options):
        code, length = struct.unpack_from(endian + "HH", options, pos)
        pos += 4
        if code == 0:
            break
        if code == 9 and length >= 1 and pos < len(options):
            v = options[pos]
            return 2.0 ** -(v & 0x7F) if v & 0x80 else 10.0 ** -v
        pos += (length + 3) & ~3
    return 1e-6


def iter_packets(path) -> Iterator[tuple[float, int, bytes]]:
    """Yield (timestamp, linktype, link-layer frame) for every captured packet."""
    with open(path, "rb") as fh:
        data = fh.read()
    pos = 0
    endian = "<"
    interfaces: list[_Interface] = []
    seen_shb = False
    while pos < len(data):
        if pos + 12 > len(data):
            raise PcapngError(f"truncated block header at offset {pos}")
        raw_type = data[pos:pos + 4]
        if struct.unpack_from("<I", raw_type)[0] == _SHB:
            # The section header's byte-order magic decides the endianness of
            # this section (the block type itself is a palindrome).
            magic = data[pos + 8:pos + 12]
            if struct.unpack("<I", magic)[0] == _BYTE_ORDER_MAGIC:
                endian = "<"
            elif struct.unpack(">I", magic)[0] == _BYTE_ORDER_MAGIC:
                endian = ">"
            else:
                raise PcapngError(f"bad byte-order magic at offset {pos + 8}")
            interfaces = []
            seen_shb = True
        elif not seen_shb:
            raise PcapngError("not a pcapng file (no section header block first)")
        btype, blen = struct.unpack_from(endian + "II", data, pos)
        if blen < 12 or blen % 4 or pos + blen > len(data):
            raise PcapngError(f"bad block length {blen} at offset {pos}")
        (trailer,) = struct.unpack_from(endian + "I", data, pos + blen - 4)
        if trailer != blen:
            raise PcapngError(f"block length mismatch at offset {pos}")
        body = data[pos + 8:pos + blen - 4]
        pos += blen

        if btype == _IDB:
            if len(body) < 8:
                raise PcapngError("short interface description block")
            linktype, _reserved, _snaplen = struct.unpack_from(endian + "HHI", body, 0)
            interfaces.append(_Interface(linktype, _tsresol(body[8:], endian)))
        elif btype == _EPB:
            if len(body) < 20:
                raise PcapngError("short enhanced packet block")
            if_id, ts_hi, ts_lo, cap_len, _orig = struct.unpack_from(endian + "IIIII", body, 0)
            if if_id >= len(interfaces) or 20 + cap_len > len(body):
                raise PcapngError("enhanced packet block refers to a bad interface or length")
            iface = interfaces[if_id]
            ts = ((ts_hi << 32) | ts_lo) * iface.ts_unit
            yield ts, iface.linktype, body[20:20 + cap_len]
        elif btype == _SPB:
            if not interfaces or len(body) < 4:
                raise PcapngError("simple packet block without an interface")
            (orig_len,) = struct.unpack_from(endian + "I", body, 0)
            yield 0.0, interfaces[0].linktype, body[4:4 + orig_len]
        # any other block (name resolution, statistics, custom ...) is skipped


def _ip_payload(linktype: int, frame: bytes):
    """The IPv4 datagram inside a link-layer frame, or None."""
    if linktype == LINKTYPE_ETHERNET:
        if len(frame) < 14:
            return None
        off = 14
        (ethertype,) = struct.unpack_from("!H", frame, 12)
        while ethertype in (0x8100, 0x88A8) and len(frame) >= off + 4:
            (ethertype,) = struct.unpack_from("!H", frame, off + 2)
            off += 4
        return frame[off:] if ethertype == 0x0800 else None
    if linktype == LINKTYPE_LINUX_SLL:
        if len(frame) < 16 or struct.unpack_from("!H", frame, 14)[0] != 0x0800:
            return None
        return frame[16:]
    if linktype == LINKTYPE_NULL:
        if len(frame) < 4:
            return None
        fam_le, fam_be = struct.unpack_from("<I", frame)[0], struct.unpack_from(">I", frame)[0]
        return frame[4:] if 2 in (fam_le, fam_be) else None
    if linktype in (LINKTYPE_RAW, LINKTYPE_IPV4):
        return frame if frame[:1] and frame[0] >> 4 == 4 else None
    return None


def _ip4(addr: bytes) -> str:
    return "%d.%d.%d.%d" % tuple(addr)


def iter_udp(path) -> Iterator[UdpDatagram]:
    """Yield every IPv4/UDP datagram in a pcapng file, fragments reassembled."""
    fragments: dict = {}
    for ts, linktype, frame in iter_packets(path):
        ip = _ip_payload(linktype, frame)
        if ip is None or len(ip) < 20 or ip[0] >> 4 != 4:
            continue
        ihl = (ip[0] & 0x0F) * 4
        (total_len,) = struct.unpack_from("!H", ip, 2)
        if ihl < 20 or total_len < ihl or len(ip) < total_len:
            continue  # malformed or truncated by the snap length
        ip_id, frag = struct.unpack_from("!HH", ip, 4)
        proto = ip[9]
        src, dst = ip[12:16], ip[16:20]
        body = ip[ihl:total_len]
        if proto != 17:
            continue
        more, frag_off = frag & 0x2000, (frag & 0x1FFF) * 8
        if more or frag_off:
            key = (src, dst, ip_id)
            parts = fragments.setdefault(key, {})
            parts[frag_off] = (body, bool(more))
            whole = _reassemble(parts)
            if whole is None:
                continue
            del fragments[key]
            body = whole
        if len(body) < 8:
            continue
        sport, dport, ulen = struct.unpack_from("!HHH", body, 0)
        if ulen < 8 or ulen > len(body):
            continue
        yield UdpDatagram(ts, _ip4(src), sport, _ip4(dst), dport, bytes(body[8:ulen]))


def _reassemble(parts: dict):
    expected = 0
    out = bytearray()
    for off in sorted(parts):
        if off != expected:
            return None
        body, more = parts[off]
        out += body
        expected += len(body)
        if not more:
            return bytes(out)
    return None


def read_udp(path) -> list[UdpDatagram]:
    """All UDP datagrams of a pcapng file, in capture order."""
    return list(iter_udp(path))
