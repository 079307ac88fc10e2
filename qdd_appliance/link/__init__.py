"""The remote link: telemetry and commands as MAVLink 2 frames over zenoh.

The appliance publishes MAVLink 2 frames (encoding ``application/x-mavlink2``)
on a documented zenoh key space and takes operator commands the same way. The
control loop never calls zenoh: it hands frames to a bounded, drop-on-full
outbox that a publisher thread drains.

Modules:

- ``keys``: the key space (``qdd/<device>/telemetry/<MSG>``, ``events``,
  ``cmd``, ``ack``, ``presence``; operator presence) and name validation;
- ``session``: :class:`~qdd_appliance.link.session.LinkConfig`, the zenoh
  configuration it builds (profiles ``normal`` and ``high-latency``) and
  opening a session;
- ``outbox``: the non-blocking hand-off from the control loop to zenoh
  publishers;
- ``frames`` and ``dialect/``: MAVLink framing and the message set.

This package imports nothing heavy; import the submodules you need.
"""
