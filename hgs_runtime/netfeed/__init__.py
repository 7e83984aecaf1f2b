"""The network feed's sockets: simulator vehicle states and host control as UDP datagrams.

``receiver`` holds the non-blocking sockets (allowed senders, port in use) and the sender the
emulator uses; ``csvsender`` is ``hgs feed`` (a CSV of vehicle states sent at its own timing).
The datagrams' layout and checks are ``protocol.datagrams``: the core judges a datagram as it
judges a frame.

May import: ``protocol``, ``configuration``.
"""
