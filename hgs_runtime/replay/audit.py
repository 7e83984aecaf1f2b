"""Safety audit of a log: the output checker's rules over every command frame recorded in it.

``hgs replay LOG --check`` judges the command frames *as they were sent* (their bytes from
the log, nothing recomputed), of the runtime or of any other controller, with the checker
(:func:`hgs_runtime.core.checker.check_command`) against the steering unit's envelope:

* the frames are the controller's commands as the cycle reconstruction finds them
  (:mod:`.cycles`: the sent command-ID frames; in a log without direction flags, every
  command-ID frame), plus the final frame after the loop;
* each is decoded with the command message's codec; a frame that does not decode (CRC, DLC,
  a value outside the signal's range) is the violation ``UNREADABLE``;
* the rate is judged against the previous decoded command, over the time between them: the
  cycle grid (``k · period``) when the cycle index comes from the status frames (the
  runtime's own clock, which its checker used), else the frames' time stamps;
* where a status frame gives the cycle's state, ``FAULT`` must be 0 N·m and disabled and
  ``STANDBY`` (no guidance granted) disabled at 0 N·m; the final frame must be 0 N·m and
  disabled; elsewhere a state is not known and those rules are not applied;
* a *received* frame with the command ID is another controller's command to the same unit: each
  that asks more torque than the envelope's bound is the violation ``FOREIGN_OVER_BOUND`` (the
  others are counted as ``foreign_commands``; the live watchdog faults on any of them).
"""

from __future__ import annotations

from dataclasses import dataclass, field

from ..core.checker import Envelope, Violation, check_command
from ..protocol import RejectReason
from ..core.supervisor import State
from .cycles import INDEX_FROM_STATUS, reconstruct
from .logdata import LogData

UNREADABLE = "UNREADABLE"
FOREIGN_OVER_BOUND = "FOREIGN_OVER_BOUND"


@dataclass
class Finding:
    cycle: int
    t_s: float  # since the log's first frame
    rule: str  # a checker Violation name, or UNREADABLE
    torque_nm: float | None
    previous_nm: float
    enable: bool | None
    state: str | None  # the cycle's state from its status frame, if known
    detail: str = ""

    def as_dict(self) -> dict:
        return dict(self.__dict__)


@dataclass
class Audit:
    frames_checked: int = 0
    findings: list[Finding] = field(default_factory=list)
    index_source: str = ""
    foreign_commands: int = 0
    envelope: dict = field(default_factory=dict)

    def by_rule(self) -> dict[str, int]:
        counts: dict[str, int] = {}
        for f in self.findings:
            counts[f.rule] = counts.get(f.rule, 0) + 1
        return counts

    def as_dict(self) -> dict:
        return {"frames_checked": self.frames_checked, "violations": len(self.findings),
                "by_rule": self.by_rule(), "list": [f.as_dict() for f in self.findings],
                "index_source": self.index_source, "foreign_commands": self.foreign_commands,
                "envelope": self.envelope}


class _Decoder:
    """The command and status frames of ``params.protocol`` read back from their bytes."""

    def __init__(self, params) -> None:
        cmd = params.protocol.command
        self.check = cmd.check
        self.torque_i = cmd.logical.index("torque_request")
        self.enable_i = cmd.logical.index("enable") if "enable" in cmd.logical else -1
        st = params.protocol.status
        self.status_check = st.check if st is not None else None
        self.state_i = st.logical.index("state") if st is not None and "state" in st.logical else -1

    def command(self, payload: bytes) -> tuple[float, bool] | str:
        """(torque N·m, enable), or why the frame does not decode."""
        reason, values, _counter, _seq = self.check(payload, len(payload))
        if reason != RejectReason.NONE:
            return RejectReason(reason).name
        torque = float(values[self.torque_i])
        return torque, (bool(values[self.enable_i]) if self.enable_i >= 0 else torque != 0.0)

    def state(self, payload: bytes | None) -> State | None:
        if payload is None or self.status_check is None or self.state_i < 0:
            return None
        reason, values, _counter, _seq = self.status_check(payload, len(payload))
        if reason != RejectReason.NONE:
            return None
        try:
            return State(int(values[self.state_i]))
        except ValueError:
            return None


def envelope_dict(env: Envelope) -> dict:
    return {"max_torque_nm": env.max_torque, "max_rate_up_nm_per_s": env.rate_up,
            "max_rate_down_nm_per_s": env.rate_down, "resolution_nm": env.resolution}


def audit(params, log: LogData) -> Audit:
    """Every command frame of ``log`` judged by the checker's rules (see the module text)."""
    env: Envelope = params.config.command.envelope
    dec = _Decoder(params)
    c = reconstruct(params, log)
    result = Audit(index_source=c.index_source, foreign_commands=c.foreign_commands, envelope=envelope_dict(env))
    t0 = log.ts[0] if len(log.ts) else 0.0
    on_grid = c.index_source == INDEX_FROM_STATUS
    prev, prev_k, prev_t = 0.0, None, None
    frames = [(c.k[j], c.t_rec[j], c.cmd[j], dec.state(c.status[j]), False) for j in range(len(c.cmd))]
    if c.final_frame is not None and frames:
        last = frames[-1]
        frames.append((last[0] + 1, last[1] + params.period, c.final_frame, None, True))
    for k, t, payload, state, final in frames:
        if payload is None:
            continue  # that cycle's command never reached the bus
        result.frames_checked += 1
        read = dec.command(payload)
        state_name = state.name if state is not None else None
        if isinstance(read, str):
            result.findings.append(Finding(cycle=k, t_s=t - t0, rule=UNREADABLE, torque_nm=None, previous_nm=prev,
                                           enable=None, state=state_name, detail=read))
            continue
        torque, enable = read
        if prev_k is None:
            dt = params.config.command.send_period  # (the command phase's first frame: one of its periods)
        else:
            dt = (k - prev_k) * params.period if on_grid else t - prev_t
        fault = state is State.FAULT
        engaged = not final and state is not State.STANDBY and not fault
        v = check_command(torque, enable, prev, dt, env, fault, engaged)
        if v is not Violation.OK:
            result.findings.append(Finding(cycle=k, t_s=t - t0, rule=v.name, torque_nm=torque, previous_nm=prev,
                                           enable=enable, state=state_name,
                                           detail="the final frame" if final else ""))
        prev, prev_k, prev_t = torque, k, t
    result.findings += foreign_over_bound(params, log, dec, env, t0)
    return result


def foreign_over_bound(params, log: LogData, dec: _Decoder, env: Envelope, t0: float) -> list[Finding]:
    """The received frames with the command ID (another controller's) asking more than the bound."""
    if not log.has_direction:
        return []  # every command-ID frame is then taken as the runtime's own, and judged above
    cmd = params.protocol.command
    found = []
    for f in log.frames:
        if f.arbitration_id != cmd.frame_id or f.is_extended_id != cmd.is_extended or not f.is_rx or f.is_error_frame:
            continue
        read = dec.command(bytes(f.data))
        # the checker's bound rule alone: enabled, engaged, no change from the frame before
        if not isinstance(read, str) and check_command(read[0], True, read[0], params.period, env, False,
                                                       True) is Violation.OVER_BOUND:
            found.append(Finding(cycle=-1, t_s=f.timestamp - t0, rule=FOREIGN_OVER_BOUND, torque_nm=read[0],
                                 previous_nm=0.0, enable=read[1], state=None,
                                 detail="a received frame: another controller's command"))
    return found
