"""mDNS with python-zeroconf: robots by hostname, the relay as a DNS-SD service.

Stock MicroPython on the ESP32 answers mDNS for its own hostname (`pack-<id>.local`, set by
hal_esp32 before WiFi comes up) with an A record; it advertises no service. So robots are found
by resolving their names, the relay by browsing its service type.

    discover(ids, timeout_s, interfaces) -> ({id: "a.b.c.d"}, [(name, host, port, properties)])
    resolve_robots(ids, timeout_s, interfaces) -> {id: "a.b.c.d"}
    r = register_relay(port, name="pack-relay", addresses=None, interfaces=None); r.close()

discover() waits for the answers, at most timeout_s: it ends as soon as every robot asked for
has answered and a relay has been found (and RELAY_SETTLE_S has passed with no other), so on a
slow or busy network a longer timeout only costs time when something is missing.

interfaces: None for every interface, or a list of addresses (["127.0.0.1"] in the tests).
"""
import asyncio
import socket

RELAY_TYPE = "_pack-relay._udp.local."
# Once a relay has answered and been resolved, discovery waits this much longer for others
# (responders spread their answers to a shared question over 20-120 ms, RFC 6762 section 6),
# then ends; with no relay it waits the whole timeout.
RELAY_SETTLE_S = 0.5
RELAY_RESOLVE_MIN_S = 0.5  # a relay seen just before the timeout still gets this long to resolve


def hostname(rid):
    return "pack-%d.local." % rid


def _zc_args(interfaces):
    from zeroconf import InterfaceChoice, IPVersion
    return {"interfaces": interfaces or InterfaceChoice.All, "ip_version": IPVersion.V4Only}


# Discovery is a one-shot querier (RFC 6762 section 5.1): its queries leave from a port of its
# own, not 5353, and every responder (python-zeroconf, avahi, ESP-IDF's on the robots) answers
# them at once by unicast to that port. A querier on 5353 shares the port with every other mDNS
# socket on the PC (the relay's advertisement, avahi, another zeroconf), all bound with
# SO_REUSEPORT. A unicast answer to <address>:5353 (what a QU question asks for, and what a
# python-zeroconf responder sends to one when it has multicast the record lately, as a relay
# that has just registered has) reaches only one of those sockets, chosen by a hash of the
# addresses, often not the querier's; and a multicast answer to a record multicast in the last
# second is held back a second (RFC 6762 section 14). The questions are python-zeroconf's
# usual ones (QU first, then QM); the source port decides that the answer comes back to us.
async def _discover(ids, timeout_s, interfaces, relays):
    from zeroconf import AddressResolverIPv4
    from zeroconf.asyncio import AsyncZeroconf
    loop = asyncio.get_running_loop()
    deadline = loop.time() + timeout_s
    azc = AsyncZeroconf(unicast=True, **_zc_args(interfaces))
    try:
        resolvers = {rid: AddressResolverIPv4(hostname(rid)) for rid in ids}
        robots = asyncio.gather(*(r.async_request(azc.zeroconf, timeout_s * 1000)
                                  for r in resolvers.values()))
        try:
            out = await _browse_relays(azc, deadline) if relays else []
        finally:
            await robots  # each ends as soon as its robot answers, or at the timeout
        found = {rid: r.parsed_addresses()[0] for rid, r in resolvers.items()
                 if r.parsed_addresses()}
        return found, out
    finally:
        await azc.async_close()


async def _browse_relays(azc, deadline):
    """Relays advertised as RELAY_TYPE, each resolved: until one is found and no other has
    appeared for RELAY_SETTLE_S, or the deadline. -> [(name, address, port, properties)]"""
    from zeroconf import ServiceStateChange
    from zeroconf.asyncio import AsyncServiceBrowser, AsyncServiceInfo
    loop = asyncio.get_running_loop()
    tasks = {}  # full name -> task resolving it to a row (or None)
    last_new = [loop.time()]

    async def resolve(name):
        info = AsyncServiceInfo(RELAY_TYPE, name)
        ms = 1000 * max(RELAY_RESOLVE_MIN_S, deadline - loop.time())
        if await info.async_request(azc.zeroconf, ms) and info.parsed_addresses():
            props = {k.decode(): (v or b"").decode() for k, v in info.properties.items()}
            return (name[:-len(RELAY_TYPE) - 1], info.parsed_addresses()[0], info.port, props)
        return None

    def seen(zeroconf, service_type, name, state_change):  # called in this loop
        if state_change is not ServiceStateChange.Removed and name not in tasks:
            tasks[name] = loop.create_task(resolve(name))
            last_new[0] = loop.time()

    browser = AsyncServiceBrowser(azc.zeroconf, RELAY_TYPE, handlers=[seen])
    try:
        while loop.time() < deadline:
            ts = list(tasks.values())
            if ts and all(t.done() for t in ts) \
                    and any(t.exception() is None and t.result() for t in ts) \
                    and loop.time() - last_new[0] >= RELAY_SETTLE_S:
                break
            await asyncio.sleep(0.02)
    finally:
        await browser.async_cancel()
    rows = await asyncio.gather(*tasks.values(), return_exceptions=True)  # late ones: own limit
    return [r for r in rows if isinstance(r, tuple)]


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
