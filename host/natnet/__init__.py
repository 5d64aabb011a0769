"""NatNet (OptiTrack Motive): the message layer, parser and encoder without sockets (types, parse,
encode, re-exported here), the client that talks to Motive (client) and the pcapng reader of
Wireshark captures (pcapng). Imports the standard library only.

One import for everything::

    from host import natnet
    info = natnet.parse_packet(reply, None)             # NAT_SERVERINFO
    frame = natnet.parse_packet(datagram, info.version)  # NAT_FRAMEOFDATA
    names = defs.rigid_body_names()                      # {id: name} from NAT_MODELDEF
    data = natnet.encode_frame(frame, (4, 1))            # the fake Motive's side

The message layer is three modules, to stay readable:
- ``types``: message ids, NatNetError, versions, the message classes;
- ``parse``: ``parse_packet`` / ``try_parse_packet``;
- ``encode``: ``encode_packet`` and one ``encode_*`` per message.

Versions: parsing and encoding know the layouts of NatNet 2.5-2.11, 3.0,
3.1, 4.0, 4.1 and 4.2. Checked against real Motive bytes: 3.0 (Motive 2.1:
single packets and a whole session, agreeing with OptiTrack's SampleClient)
and 2.5 / 2.7 / 2.9 frames (Motive 1.5 / 1.7 / 1.9). The 2.6, 2.8, 2.10,
2.11, 3.1 and 4.x layouts follow the NatNet SDK's PacketClient.cpp /
NatNetClient.py and are only checked by round trips.
"""

from . import encode as _encode
from . import parse as _parse
from . import types as _types
from .encode import *  # noqa: F401,F403  encode_packet, encode_frame, ...
from .parse import *  # noqa: F401,F403  parse_packet, try_parse_packet, peek_message_id
from .types import *  # noqa: F401,F403  ids, NatNetError, versions, message classes

__all__ = _types.__all__ + _parse.__all__ + _encode.__all__
