"""HIL: the network feed on vcan. The runtime's loop (in this process, socketcan on vcan) takes
the steering unit's frames from vcan and the simulator's state as UDP datagrams on the guest's
loopback; the plant node (a thread here) sends both. Checked on the frames a third socket sees
on vcan:

* guidance engages on the UDP-fed vehicle state;
* a flood of well-formed records from another loopback address (127.0.0.2, not an allowed
  sender) does not move the vehicle: guidance stays ACTIVE and the lane errors on
  ``HGS_Status`` stay those of the real vehicle;
* the simulator freezes (repeats its last datagram): the command on vcan is 0 within 3 of the
  runtime's frames of the fault condition (3 bad records, or the state older than 3 periods)
  and ``HGS_Status`` carries VEHICLE_INVALID or VEHICLE_STALE.
"""

from __future__ import annotations

import threading
import time

import pytest

from hgs_runtime.configuration.startup import start_up
from hgs_runtime.core.supervisor import Fault, State
from udpkit import free_udp_port

from . import hilkit as hk

RATE_HZ = 20.0  # slow enough for the loop, the plant and the flood to share this process's CPU in the guest
GUEST_SETS = ["live.spin_s=0", "watchdog.deadline_misses_to_fault=120", "watchdog.deadline_miss_window_cycles=120"]


class FreezableSender:
    """The plant's datagram sender; ``freeze()`` makes it repeat its last datagram from then on."""

    def __init__(self, sender) -> None:
        self.sender = sender
        self.frozen: bytes | None = None
        self.last = b""
        self.frozen_at: float | None = None

    def freeze(self) -> None:
        self.frozen, self.frozen_at = self.last, time.time()

    def send(self, datagram: bytes) -> bool:
        if self.frozen is not None:
            return self.sender.send(self.frozen)
        self.last = datagram
        return self.sender.send(datagram)

    def close(self) -> None:
        self.sender.close()


def flood(port: int, stop: threading.Event) -> int:
    from hgs_runtime.protocol.datagrams import encode_vehicle
    from hgs_runtime.netfeed.receiver import UdpSender

    s = UdpSender("127.0.0.1", port, source="127.0.0.2")
    seq = 10 ** 6
    while not stop.is_set():
        s.send(encode_vehicle(sequence=seq, sim_time=0.0, x=0.0, y=40.0, yaw=0.0, speed=15.0, yaw_rate=0.0))
        seq += 1
        time.sleep(0.0005)
    s.close()
    return s.sent


def test_udp_vehicle_feed_on_vcan_survives_a_foreign_flood_and_cuts_a_frozen_simulator(
        vcan_channel, make_bus, tmp_path, hil_observe) -> None:
    from hgs_runtime.configuration.settings import load_config
    from hgs_runtime.canbus.adapters import open_bus
    from hgs_runtime.live.loop import LiveLoop
    from hgs_runtime.configuration.params import build_params
    from hgs_runtime.sim.emulator import Emulator, udp_sender
    from hgs_runtime.sim.node import build_node
    from hgs_runtime.netfeed.receiver import open_udp_source

    from .conftest import FrameRecorder

    course = hk.write_course(tmp_path)
    port = free_udp_port()
    cfg = load_config(str(hk.CONFIG), None, [f"course={course}", f"bus.channel={vcan_channel}",
                                             f"rate_hz={RATE_HZ:g}", "vehicle_feed=udp", f"udp.vehicle_port={port}",
                                             "udp.allowed_senders=[127.0.0.1]", *GUEST_SETS])
    params = build_params(cfg)
    proto = hk.Proto([f"course={course}", f"rate_hz={RATE_HZ:g}", *GUEST_SETS])
    cmd_id, status_id = params.protocol.command.frame_id, params.protocol.status.frame_id
    udp = open_udp_source(cfg)
    sender = FreezableSender(udp_sender(cfg))
    plant_bus = make_bus(can_filters=[{"can_id": cmd_id, "can_mask": 0x7FF, "extended": False}])
    plant = Emulator(build_node(start_up(cfg, simulated=True, params=params)), plant_bus, params.period, udp=sender)
    loop_bus = open_bus(cfg.bus, params.protocol)
    loop = LiveLoop(params, loop_bus, cfg.live, cfg.watchdog.late_threshold_s, udp=udp)
    tap = FrameRecorder(make_bus(), "observer", rcvbuf=1 << 22).start()
    threads = [threading.Thread(target=plant.run, daemon=True), threading.Thread(target=loop.run, daemon=True)]
    for th in threads:
        th.start()
    stop_flood = threading.Event()
    flooded: list[int] = []
    try:
        deadline = time.monotonic() + hk.scaled(30.0)
        while time.monotonic() < deadline:
            st = [proto.dec_status(m) for m in tap.frames(status_id)[-int(RATE_HZ):]]
            if len(st) >= RATE_HZ and all(s.state == State.ACTIVE for s in st):
                break
            time.sleep(0.1)
        else:
            pytest.fail("guidance never ACTIVE for 1 s on the UDP-fed vehicle state")
        t_flood = time.time()
        fl = threading.Thread(target=lambda: flooded.append(flood(port, stop_flood)), daemon=True)
        fl.start()
        time.sleep(hk.scaled(1.5))
        stop_flood.set()
        fl.join(5.0)
        t_flood_end = time.time()
        time.sleep(10 * params.period)
        sender.freeze()
        time.sleep(hk.scaled(20 * params.period))
    finally:
        stop_flood.set()
        loop.stop_now()
        plant.stop()
        for th in threads:
            th.join(timeout=5.0)
        tap.stop()
        loop_bus.shutdown()
        udp.close()
        sender.close()

    statuses = [proto.dec_status(m) for m in tap.frames(status_id)]
    during = [s for s in statuses if t_flood <= s.ts <= t_flood_end]
    hil_observe("udp foreign flood", f"{udp.foreign} foreign datagrams dropped of {sum(flooded)} sent; "
                                     f"{len(during)} status frames during it")
    assert udp.foreign > 100 and during
    assert all(s.state == State.ACTIVE and abs(s.e_y) < 1.0 for s in during)  # the flood's vehicle is 40 m off

    frozen_at = sender.frozen_at
    after = [proto.dec_command(m) for m in tap.frames(cmd_id) if m.timestamp > frozen_at]
    # the first frozen datagram may land in the next cycle: 3 repeats judged, then the cut
    cut_by = 3 + 3 + 1
    assert len(after) > cut_by
    assert all(c.torque == 0.0 and not c.enable for c in after[cut_by:cut_by + 5]), after[:cut_by + 5]
    faults = {s.fault for s in statuses if s.ts > frozen_at}
    hil_observe("udp frozen simulator", f"command 0 from frame {next(i for i, c in enumerate(after) if c.torque == 0.0)}"
                                        f" after the freeze; faults {sorted(Fault(f).name for f in faults)}")
    assert faults & {Fault.VEHICLE_INVALID, Fault.VEHICLE_STALE}
