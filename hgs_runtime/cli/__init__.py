"""The ``hgs`` command line: the parser, and each command's module.

The parser is built here; each subcommand is one module of this package with a
``run_cli(args) -> int`` that takes the parsed arguments, calls the library, prints
and returns the exit status:

=================  ==============================================================
``run``            :mod:`.run` (the live loop, :func:`hgs_runtime.live.session.run_live`)
``sim``            :mod:`.sim` (lock-step simulation)
``emulate``        :mod:`.emulate` (the emulator node on a bus)
``commission``     :mod:`.commission` (the commissioning routine of a newly wired unit)
``feed``           :mod:`.feed` (a CSV of vehicle states as UDP datagrams)
``control``        :mod:`.control` (the host's requests as signed control datagrams)
``replay``         :mod:`.replay` (a recorded log through the step, or onto a bus)
``analyze``        :mod:`.analyze` (metrics and plots of trials)
``check-config``   :mod:`.config`
``dbc``            :mod:`.config`
``interfaces``     :mod:`.interfaces` (the CAN interfaces usable here)
``monitor``        :mod:`.monitor` (the live monitor in a browser)
``sweep``          :mod:`.sweep` (a sweep's points on a Dask cluster, into one table)
=================  ==============================================================

The exit statuses, and the rule the parser's epilog states, are :mod:`.exits`: every
command returns one of its statuses; an interrupt that reaches :func:`main` is 130.

May import: every room (the shell of shells).
"""

from __future__ import annotations

import argparse
import os
import sys
from typing import NoReturn

from .. import __version__, _accel
from ..configuration.settings import ConfigError
from ..files import read_once
from ..recording.crashtrace import trace_to_stderr
from ..canbus.adapters import BusOpenError
from ..logs import configure
from .exits import EXIT_BROKEN_PIPE, EXIT_BUS, EXIT_CONFIG, EXIT_INTERRUPTED, EXIT_USAGE, RULE as EXIT_RULE

CONDITIONS = ("normal", "low-visibility", "declined-attention", "hands-off")
# what ``hgs analyze --by`` groups the box plots by: a trial's ids (analysis.trials.Trial.ids), its
# folder's name (trial) or nothing; the option's choices and its help are made from this one list
GROUPINGS = ("condition", "participant", "trial", "preset", "course", "kind", "none")
# the fields of an ``--inject`` value, as hgs_runtime.sim.node.Injection.parse reads them
INJECT_METAVAR = "KIND[@START[:DURATION[:VALUE]]]"
# where hgs run --telemetry sends and hgs monitor listens by default (127.0.0.1, UDP)
TELEMETRY_PORT = 47812
INJECT_FIELDS = ("START: s from the start (default 0), DURATION: s (default: to the end), VALUE: the "
                 "kind's amount (delay, command-latency: s; flood: frames per cycle; torque-scale: the "
                 "factor; driver-turn: N·m; lane-change: m); an empty field keeps its default")


# ---------------------------------------------------------------------------
# the commands: each imports its module when it runs (python-can, numpy, the
# simulator... load only for the command that needs them)


def run_command(args) -> int:
    from .run import run_cli

    return run_cli(args)


def check_config_command(args) -> int:
    from .config import check_config_cli

    return check_config_cli(args)


def dbc_command(args) -> int:
    from .config import dbc_cli

    return dbc_cli(args)


def sim_command(args) -> int:
    from .sim import run_cli

    return run_cli(args)


def emulate_command(args) -> int:
    from .emulate import run_cli

    return run_cli(args)


def commission_command(args) -> int:
    from .commission import run_cli

    return run_cli(args)


def feed_command(args) -> int:
    from .feed import run_cli

    return run_cli(args)


def control_command(args) -> int:
    from .control import run_cli

    return run_cli(args)


def replay_command(args) -> int:
    from .replay import run_cli

    return run_cli(args)


def analyze_command(args) -> int:
    from .analyze import run_cli

    return run_cli(args)


def interfaces_command(args) -> int:
    from .interfaces import run_cli

    return run_cli(args)


def session_command(args) -> int:
    from .sessions import run_cli

    return run_cli(args)


def report_command(args) -> int:
    from .experiment_report import run_cli

    return run_cli(args)


def monitor_command(args) -> int:
    from .monitor import run_cli

    return run_cli(args)


def sweep_command(args) -> int:
    from .sweep import run_cli

    return run_cli(args)


COMMANDS = {
    "run": run_command,
    "check-config": check_config_command,
    "dbc": dbc_command,
    "sim": sim_command,
    "emulate": emulate_command,
    "commission": commission_command,
    "feed": feed_command,
    "control": control_command,
    "replay": replay_command,
    "analyze": analyze_command,
    "interfaces": interfaces_command,
    "session": session_command,
    "report": report_command,
    "monitor": monitor_command,
    "sweep": sweep_command,
}


def main(argv: list[str] | None = None) -> int:
    """Parse ``argv`` (default: the command line), run the command, return its exit status."""
    try:
        args = build_parser().parse_args(argv)
    except SystemExit as e:  # --help, --version, or a usage error argparse has printed
        return e.code if isinstance(e.code, int) else EXIT_USAGE
    configure(getattr(args, "log_format", "console"), getattr(args, "log_level", "info"))
    trace_to_stderr()  # a crash leaves a trace (a trial's shell puts it into the trial's folder)
    try:
        with read_once():  # every input file read from disk once (hgs_runtime.files)
            return COMMANDS[args.command](args)
    except ConfigError as e:
        print(f"hgs: config error: {e}", file=sys.stderr)
        return EXIT_CONFIG
    except BusOpenError as e:
        print(f"hgs: {e}", file=sys.stderr)
        return EXIT_BUS
    except BrokenPipeError:  # the reader went away (`hgs dbc | head`): nothing more to say
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return EXIT_BROKEN_PIPE
    except KeyboardInterrupt:  # a command that handles its interruption itself returns 130 with its own line
        print(f"hgs {args.command}: interrupted", file=sys.stderr)
        return EXIT_INTERRUPTED


# ---------------------------------------------------------------------------
# argument types


def positive_float(text: str) -> float:
    """A number > 0 (argparse type)."""
    try:
        v = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number > 0, got {text!r}") from None
    if not v > 0:
        raise argparse.ArgumentTypeError(f"expected a number > 0, got {text!r}")
    return v


def duration_seconds(text: str) -> float:
    """A duration in seconds, finite and > 0 (argparse type)."""
    try:
        v = float(text)
    except ValueError:
        v = float("nan")
    if not 0 < v < float("inf"):
        raise argparse.ArgumentTypeError(f"expected a duration in seconds > 0, got {text!r}")
    return v


# ---------------------------------------------------------------------------
# the parser


class Parser(argparse.ArgumentParser):
    """The parser of ``hgs`` and, through ``add_subparsers`` (which makes its parsers of the
    parent's class), of every subcommand: an argument error is one line on stderr, naming the
    command and pointing at its help, and exit status 2 (argparse's own prints the whole usage
    block first)::

        hgs run: error: argument --duration: expected a duration in seconds > 0, got 'abc' (see hgs run --help)
    """

    def error(self, message: str) -> NoReturn:
        self.exit(EXIT_USAGE, f"{self.prog}: error: {message} (see {self.prog} --help)\n")

    def parse_args(self, args=None, namespace=None):
        """argparse's, but arguments no parser took are an error of the subcommand they were
        given to (argparse's own blames the top parser: ``hgs: error: unrecognized arguments``)."""
        ns, extras = self.parse_known_args(args, namespace)
        if extras:
            self._command_parser(ns).error(f"unrecognized arguments: {' '.join(extras)}")
        return ns

    def _command_parser(self, ns: argparse.Namespace) -> "Parser":
        """The parser of the (sub)command ``ns`` chose."""
        for action in self._actions:
            if isinstance(action, argparse._SubParsersAction):
                name = getattr(ns, action.dest, None)
                chosen = action.choices.get(name) if isinstance(name, str) else None
                if isinstance(chosen, Parser):
                    return chosen._command_parser(ns)
        return self


class VersionAction(argparse.Action):
    """``--version``: one line (argparse's own would fold it to the terminal's width)."""

    def __call__(self, parser, namespace, values, option_string=None):
        print(f"hgs_runtime {__version__}, {_accel.describe_build()}")
        parser.exit()


def build_parser() -> argparse.ArgumentParser:
    ap = Parser(prog="hgs", description="Haptic guidance steering runtime", epilog=EXIT_RULE)
    ap.add_argument("--version", action=VersionAction, nargs=0,
                    help="print the version, the build variant and its toolchain, and exit")
    sub = ap.add_subparsers(dest="command", required=True)
    add_run_parser(sub)
    add_config_parsers(sub)
    add_sim_parser(sub)
    add_emulate_parser(sub)
    add_commission_parser(sub)
    add_feed_parser(sub)
    add_control_parser(sub)
    add_replay_parser(sub)
    add_analyze_parser(sub)
    from .experiment_report import add_report_parser
    from .sessions import add_session_parser

    add_session_parser(sub, add_telemetry_option)
    add_report_parser(sub)
    add_monitor_parser(sub)
    from .sweep import add_sweep_parser

    add_sweep_parser(sub, add_config_options)
    p = sub.add_parser("interfaces", help="the CAN interfaces python-can can use here, and what the others need")
    p.add_argument("--json", action="store_true", help="print the survey as one JSON object")
    p.add_argument("--all", action="store_true",
                   help="also ask every interface python-can knows (slow: some wait for network replies)")
    return ap


def add_config_options(p: argparse.ArgumentParser) -> None:
    """--config, --preset, --set and the log options of the commands that run the step."""
    p.add_argument("--config", "-c", default=None, help="config file (default: config/default.yaml)")
    p.add_argument("--preset", default=None, help="preset merged over the config (config/presets/NAME.yaml)")
    p.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE",
                   help="override one config value, e.g. --set guidance.gains.k1=0.5 (repeatable)")
    p.add_argument("--log-format", choices=("console", "json"), default="console")
    p.add_argument("--log-level", default="info", choices=("debug", "info", "warning", "error"))


def add_telemetry_option(p: argparse.ArgumentParser, paced: str = "") -> None:
    """``--telemetry [PORT]`` of the commands that drive the live loop (``hgs run``, ``hgs session``)
    and of those that step faster than real time (``hgs sim``, ``hgs replay``: ``paced`` says when
    their cycles go out)."""
    p.add_argument("--telemetry", type=whole_number(1, 65535), nargs="?", const=TELEMETRY_PORT, default=None,
                   metavar="PORT", help=f"send each cycle's telemetry to 127.0.0.1:PORT for hgs monitor "
                                        f"(PORT default {TELEMETRY_PORT}; without the option: none){paced}")


def add_recording_options(p: argparse.ArgumentParser) -> None:
    g = p.add_argument_group("recording")
    g.add_argument("--out", default=None,
                   help="trial folder (default: trials/<YYYYmmdd-HHMMSS>[-<participant>-<condition>-<trial>])")
    g.add_argument("--can-log", default="blf", choices=("blf", "asc", "log", "mf4"),
                   help="CAN log format (default blf; mf4 is recorded as BLF and converted at the end)")
    g.add_argument("--participant", default=None, help="participant id (manifest, folder name)")
    g.add_argument("--condition-id", default=None, help="condition id (manifest, folder name)")
    g.add_argument("--trial", default=None, help="trial id (manifest, folder name)")
    g.add_argument("--no-record", action="store_true", help="write no trial folder")


def add_run_parser(sub) -> None:
    p = sub.add_parser("run", help="run the 120 Hz guidance loop on a CAN bus")
    add_config_options(p)
    p.add_argument("--duration", type=duration_seconds, default=None,
                   help="stop after this many seconds (default: live.duration_s; on the emulated unit and "
                        "simulator, sim.duration_s: the shipped demo's 100 s drive the straight and the bend)")
    p.add_argument("--no-status", action="store_true", help="no live one-line status")
    add_telemetry_option(p)
    p.add_argument("--json", action="store_true", help="print the summary as one JSON object")
    add_recording_options(p)


def add_config_parsers(sub) -> None:
    p = sub.add_parser("check-config", help="validate a config file and print it resolved")
    p.add_argument("file", nargs="?", default=None)
    p.add_argument("--preset", default=None)
    p.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE")

    p = sub.add_parser("dbc", help="print the protocol (mapped messages and signals) as a table")
    p.add_argument("--config", "-c", default=None)
    p.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE",
                   help="override one config value, e.g. --set unit=sensodrive (repeatable)")


def add_sim_parser(sub) -> None:
    p = sub.add_parser("sim", help="lock-step simulation: control step + plant + driver, no bus")
    add_config_options(p)
    p.add_argument("--course", default=None, help="course name (config/courses) or file")
    p.add_argument("--condition", default=None, choices=CONDITIONS)
    p.add_argument("--pulse", action=argparse.BooleanOptionalAction, default=None,
                   help="the 1 N·m, 2 s torque pulse on the straight at sim.pulse_start_s (default: sim.pulse)")
    p.add_argument("--duration", type=duration_seconds, default=None,
                   help="seconds (default: sim.duration_s if the config sets it, else to the end of the course)")
    p.add_argument("--json", action="store_true", help="print the summary as one JSON object")
    p.add_argument("--no-progress", action="store_true")
    add_telemetry_option(p, "; once simulated, the cycles go out at --speed times real time, as if live")
    p.add_argument("--speed", type=positive_float, default=None,
                   help="--telemetry: the pace, times real time (default 1)")
    add_recording_options(p)


def add_emulate_parser(sub) -> None:
    p = sub.add_parser("emulate", help="emulated steering unit + simulator as a CAN node")
    add_config_options(p)
    p.add_argument("--duration", type=duration_seconds, default=None, help="stop after this many seconds")
    p.add_argument("--condition", default=None, choices=CONDITIONS)
    p.add_argument("--inject", action="append", default=[], metavar=INJECT_METAVAR,
                   help=f"fault injection ({INJECT_FIELDS}), e.g. crc@5, drop-steering@5:1, stall@8, "
                        "flood@2:3, second-controller@4, wrong-dlc@5, counter@5, delay@5:1:0.2, "
                        "motor-reversed, torque-scale@0::0.5, command-latency@0::0.04 (repeatable)")


def add_commission_parser(sub) -> None:
    p = sub.add_parser("commission", help="check a newly wired steering unit: feeds, latency, torque sign and scale")
    add_config_options(p)
    p.add_argument("--yes", action="store_true",
                   help="confirm every prompt (hands off) without asking, for scripts and tests")
    p.add_argument("--dir", default="commissioning", help="folder of the reports (default: commissioning)")
    p.add_argument("--json", action="store_true", help="print the report as one JSON object")
    p.add_argument("--inject", action="append", default=[], metavar=INJECT_METAVAR,
                   help=f"emulated unit only: a fault injection ({INJECT_FIELDS}), e.g. motor-reversed, "
                        "unit-mirrored, torque-scale@0::0.5, command-latency@0::0.04 (repeatable)")


def add_feed_parser(sub) -> None:
    p = sub.add_parser("feed", help="send a CSV of vehicle states as UDP datagrams at its own timing")
    p.add_argument("csv", help="CSV with a time column (t) and x, y, yaw, speed (SI; see hgs_runtime.netfeed.csvsender)")
    add_config_options(p)
    p.add_argument("--address", default=None, help="destination address (default: udp.emulator_address)")
    p.add_argument("--port", type=int, default=None, help="destination port (default: udp.vehicle_port)")
    p.add_argument("--speed", type=positive_float, default=1.0, help="time scale (default 1: the file's timing)")


def add_control_parser(sub) -> None:
    p = sub.add_parser("control", help="send the experiment host's request as signed datagrams to udp.control_port")
    p.add_argument("action", choices=("enable", "disable", "reset"),
                   help="enable: request guidance until --duration or Ctrl-C, then withdraw; disable: withdraw; "
                        "reset: a fault reset")
    p.add_argument("--config", "-c", default=None, help="config file (default: config/default.yaml)")
    p.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE",
                   help="override one config value, e.g. --set udp.control_port=47811 (repeatable)")
    p.add_argument("--preset", default=None, help="the guidance preset chosen, a name from control.presets")
    p.add_argument("--mark", type=whole_number(0, 0xFFFFFFFF), default=0, help="a trial mark (default 0: none)")
    p.add_argument("--duration", type=duration_seconds, default=None, help="enable: seconds to hold the request")
    p.add_argument("--address", default=None, help="destination address (default: udp.emulator_address)")
    p.add_argument("--port", type=whole_number(1, 65535), default=None,
                   help="destination port (default: udp.control_port)")


def whole_number(lo: int, hi: int):
    """An argparse type: an integer from ``lo`` to ``hi``."""
    def parse(text: str) -> int:
        try:
            v = int(text)
        except ValueError:
            v = lo - 1
        if not lo <= v <= hi:
            raise argparse.ArgumentTypeError(f"expected an integer {lo} … {hi}, got {text!r}")
        return v

    return parse


def add_replay_parser(sub) -> None:
    p = sub.add_parser("replay", help="feed a recorded CAN log through the control step (or play it onto a bus)")
    p.add_argument("log", help="a CAN log (.blf, .asc, .log, .mf4) or a trial folder")
    p.add_argument("--config", "-c", default=None,
                   help="config (default: the trial's recorded config.yaml, else config/default.yaml)")
    p.add_argument("--preset", default=None, help="merge this preset over the config (a what-if)")
    p.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE",
                   help="what-if override, e.g. --set guidance.gains.k1=0.5 (repeatable)")
    p.add_argument("--compare", action="store_true",
                   help="report max torque difference and the first diverging cycle")
    p.add_argument("--check", action="store_true",
                   help="safety audit instead of a replay: the output checker's rules over every recorded "
                        "command frame (exit 3 on a violation)")
    p.add_argument("--json", action="store_true", help="print the report as one JSON object")
    p.add_argument("--out", default=None,
                   help="folder for the recomputed cycles.csv and replay.json (default: replays/<name>-<time>)")
    p.add_argument("--no-out", action="store_true", help="write no files")
    p.add_argument("--no-progress", action="store_true")
    p.add_argument("--realtime", action="store_true", help="play the log onto a bus with its timing instead")
    add_telemetry_option(p, "; the replay steps at --speed times real time, as if live")
    p.add_argument("--speed", type=positive_float, default=1.0,
                   help="--realtime, --telemetry: the pace, times real time (default 1)")
    p.add_argument("--channel", default=None, help="--realtime: bus channel (default: the config's)")
    p.add_argument("--interface", default=None, help="--realtime: python-can interface (default: the config's)")
    p.add_argument("--all-frames", action="store_true",
                   help="--realtime: play the runtime's own frames too (default: only the received ones)")
    p.add_argument("--log-format", choices=("console", "json"), default="console")
    p.add_argument("--log-level", default="warning", choices=("debug", "info", "warning", "error"))


def add_monitor_parser(sub) -> None:
    p = sub.add_parser("monitor", help="the live monitor in a browser: charts, state, counters, controls")
    p.add_argument("--config", "-c", default=None,
                   help="the config hgs run runs (its udp.control_port, key and course; default: config/default.yaml)")
    p.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE",
                   help="override one config value, e.g. --set udp.control_port=47811 (repeatable)")
    p.add_argument("--telemetry", type=whole_number(1, 65535), default=TELEMETRY_PORT, metavar="PORT",
                   help="UDP port on 127.0.0.1 the runtime's telemetry comes to (default: %(default)s)")
    p.add_argument("--port", type=whole_number(0, 65535), default=47880,
                   help="HTTP port of the page (default: %(default)s; 0: any free one)")
    p.add_argument("--bind", default="127.0.0.1",
                   help="address of the page (default: %(default)s; any other needs the token printed at start)")
    p.add_argument("--read-only", action="store_true", help="no controls: the page shows none, the endpoint refuses")
    p.add_argument("--trial", default=None, metavar="FOLDER",
                   help="play a finished trial folder back with a time slider instead (read-only)")
    p.add_argument("--duration", type=duration_seconds, default=None, help="stop after this many seconds")


def add_analyze_parser(sub) -> None:
    p = sub.add_parser("analyze", help="driving-performance and shared-control metrics of trials")
    p.add_argument("trials", nargs="+", help="trial folders, or folders of trial folders")
    p.add_argument("--by", default="condition", choices=GROUPINGS, metavar="GROUPING",
                   help=f"grouping of the box plots, one of: {', '.join(GROUPINGS)} (default: %(default)s)")
    p.add_argument("--json", action="store_true", help="print the table as JSON")
    p.add_argument("--out", default=None, help="folder for metrics.csv/.json and the plots "
                                               "(default: analysis/<time>)")
    p.add_argument("--no-plots", action="store_true")
    p.add_argument("--parts", action="store_true", help="also one row per named course part (study III)")
