"""The hardware bridge to the T-Flex's real-time target (protocol: PROTOCOL.md, version
2: every datagram authenticated).

- ``app.bridge.protocol``: the reference codec (header, layouts, encode, decode);
  ``app.bridge.messages``: what the datagrams say (types, status bits, error codes,
  one record a message), exported by ``app.bridge.protocol`` too.
- ``app.bridge.client``: :class:`~app.bridge.client.BridgePlant` (the robot as a Plant
  over UDP) and ``connect`` (the link opened, the handshake, the plant),
  ``BridgeParams`` / ``make_bridge`` (``tflex serve --plant bridge``), ``BridgeStats``
  (for /api/status). Its parts: ``app.bridge.station_link`` (the station's socket and
  session), ``app.bridge.link`` (link accounting: counters, round trips, loss and
  reordering, jitter), ``app.bridge.commands`` (the command queue) and
  ``app.bridge.handshake`` (HELLO until the SPEC).
- ``app.bridge.target``: :class:`~app.bridge.target.VirtualTarget` (any paced Plant
  served over the protocol; ``tflex target`` is app.target, above the plant registry).
- ``app.bridge.relay``: a fault-injecting UDP relay for tests and benchmarks.
- ``app.bridge.clock``: the time every end lives on (the real clock by default);
  ``app.bridge.lockstep``: simulated time for all ends in one thread, the target
  stepped with the station over real UDP (the tests).
- ``app.bridge.auth``: the link's key (``TFLEX_BRIDGE_KEY``), session keys, MAC,
  replay window; ``app.bridge.session``: the handshake and what each end accepts.
- ``app.bridge.config``: the bridge plant's timing, statistics and parameters;
  ``app.bridge.target_config``: the virtual target's.
- ``app.bridge.status``: the target's status bits as faults; ``app.bridge.udp``: the
  station's socket; ``app.bridge.track``: setpoint bookkeeping of both ends.
"""
