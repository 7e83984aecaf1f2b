"""Hardware-in-the-loop tests on a real SocketCAN interface (vcan0).

Every test here is marked ``vcan`` and deselected by the default pytest options;
run them with ``tools/vcan-test`` (natively where the kernel has vcan, otherwise
inside a QEMU guest).
"""
