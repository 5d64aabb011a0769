"""mDNS with python-zeroconf: robots by hostname, the relay as a DNS-SD service.

Stock MicroPython on the ESP32 answers mDNS for its own hostname (`pack-<id>.local`, set by
hal_esp32 before WiFi comes up) with an A record; it advertises no service. So robots are found
by resolving their names, the relay by browsing its service type.

    resolve_robots(ids, timeout_s, interfaces) -> {id: "a.b.c.d"}
    find_relays(timeout_s, interfaces) -> [(name, host, port, properties)]
    r = register_relay(port, name="pack-relay", addresses=None, interfaces=None); r.close()

interfaces: None for every interface, or a list of addresses (["127.0.0.1"] in the tests).
"""
import asyncio
import socket
import time

RELAY_TYPE = "_pack-relay._udp.local."
RELAY_WAIT_S = 1.0  # browse for relays at least this long (or the timeout, if shorter)


def hostname(rid):
    return "pack-%d.local." % rid


def _zc_args(interfaces):
    from zeroconf import InterfaceChoice, IPVersion
    return {"interfaces": interfaces or InterfaceChoice.All, "ip_version": IPVersion.V4Only}


async def _discover(ids, timeout_s, interfaces, relays):
    from zeroconf import AddressResolverIPv4
    from zeroconf.asyncio import AsyncServiceBrowser, AsyncServiceInfo, AsyncZeroconf
    azc = AsyncZeroconf(**_zc_args(interfaces))
    try:
        names = []
        browser = None
        if relays:
            def seen(zeroconf, service_type, name, state_change):
                if name not in names:
                    names.append(name)
            browser = AsyncServiceBrowser(azc.zeroconf, RELAY_TYPE, handlers=[seen])
        t0 = time.monotonic()
        resolvers = {rid: AddressResolverIPv4(hostname(rid)) for rid in ids}
        ms = int(timeout_s * 1000)
        await asyncio.gather(*(r.async_request(azc.zeroconf, ms) for r in resolvers.values()))
        if browser is not None:  # answers to the browse come within a second
            await asyncio.sleep(max(0.0, t0 + min(timeout_s, RELAY_WAIT_S) - time.monotonic()))
        found = {rid: r.parsed_addresses()[0] for rid, r in resolvers.items()
                 if r.parsed_addresses()}
        out = []
        if browser is not None:
            await browser.async_cancel()
            for name in names:
                info = AsyncServiceInfo(RELAY_TYPE, name)
                if await info.async_request(azc.zeroconf, 1000) and info.parsed_addresses():
                    props = {k.decode(): (v or b"").decode() for k, v in info.properties.items()}
                    out.append((name[:-len(RELAY_TYPE) - 1], info.parsed_addresses()[0],
                                info.port, props))
        return found, out
    finally:
        await azc.async_close()


def discover(ids, timeout_s=2.0, interfaces=None, relays=True):
    """-> ({id: address}, [(relay name, address, port, properties)])"""
    return asyncio.run(_discover(list(ids), timeout_s, interfaces, relays))


def resolve_robots(ids, timeout_s=2.0, interfaces=None):
    return discover(ids, timeout_s, interfaces, relays=False)[0]


class Registration:
    """A service registered on the network until close()."""

    def __init__(self, zc, info):
        self.zc = zc
        self.info = info

    def close(self):
        if self.zc is not None:
            try:
                self.zc.unregister_service(self.info)
            finally:
                self.zc.close()
                self.zc = None

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()


def local_addresses():
    """This host's IPv4 addresses but loopback (ifaddr comes with zeroconf)."""
    import ifaddr
    out = [ip.ip for a in ifaddr.get_adapters() for ip in a.ips
           if isinstance(ip.ip, str) and not ip.ip.startswith("127.")]
    return out or ["127.0.0.1"]


def register_relay(port, name="pack-relay", addresses=None, interfaces=None, properties=None):
    """Advertise the relay as `<name>._pack-relay._udp.local.` on UDP `port`; -> Registration
    (close() unregisters). addresses: the relay's IPv4 addresses (default: the first of
    interfaces, else every address of this host but loopback)."""
    from zeroconf import ServiceInfo, Zeroconf
    from shared_algo import wire
    addrs = addresses or ([interfaces[0]] if interfaces else local_addresses())
    zc = Zeroconf(**_zc_args(interfaces))
    info = ServiceInfo(RELAY_TYPE, "%s.%s" % (name, RELAY_TYPE), port=port,
                       addresses=[socket.inet_aton(a) for a in addrs],
                       properties=dict({"wire": str(wire.VERSION)}, **(properties or {})),
                       server="%s.local." % name)
    try:
        zc.register_service(info, allow_name_change=True)
    except BaseException:
        zc.close()
        raise
    return Registration(zc, info)
