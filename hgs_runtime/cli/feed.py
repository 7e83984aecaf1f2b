"""``hgs feed CSV``: a vehicle-state stream from a CSV, sent as UDP datagrams at its own timing."""

from __future__ import annotations

import json
import signal
import threading

from ..configuration.settings import load_config
from ..netfeed.csvsender import play, read_states
from ..netfeed.receiver import UdpSender


def run_cli(args) -> int:
    cfg = load_config(args.config, None, args.overrides)
    states = read_states(args.csv)
    address = args.address or cfg.udp.emulator_address
    port = args.port or cfg.udp.vehicle_port
    sender = UdpSender(address, port)
    stopped = threading.Event()
    signal.signal(signal.SIGINT, lambda *_: stopped.set())
    signal.signal(signal.SIGTERM, lambda *_: stopped.set())
    try:
        summary = play(states, sender.send, speed=args.speed, stop=stopped.is_set)
    finally:
        sender.close()
    summary["target"] = f"{address}:{port}"
    print(json.dumps(summary))
    return 0
