"""The exit statuses of every ``hgs`` command, and the rule that says them (the parser's epilog,
``hgs --help`` and docs/reference/cli.md): the one place a command takes its status from.
"""

from __future__ import annotations

EXIT_DONE = 0
EXIT_FAILED = 1  # the command ran and failed: no readable trial or log, commissioning did not pass, a run's trial incomplete
EXIT_USAGE = 2  # a usage or config error, a bus that does not open, a config that does not fit the log
EXIT_CONFIG = EXIT_USAGE
EXIT_BUS = EXIT_USAGE
EXIT_FAULT = 3  # a live run that ended in FAULT, a safety audit that found a violation
EXIT_INTERRUPTED = 130  # SIGINT (Ctrl-C) or SIGTERM stopped the command before its end
EXIT_BROKEN_PIPE = 141  # as a shell reports a process ended by SIGPIPE

RULE = (
    "Exit status: 0 done, 1 the command failed (e.g. no readable trial, a commissioning that did not pass, a "
    "recorded run whose trial folder is incomplete: the recorder dropped part of it), "
    "2 a usage or config error or a bus that does not open, 3 a live run that ended in FAULT (also when "
    "interrupted) or a safety audit that found a violation, 130 interrupted: Ctrl-C, SIGINT or SIGTERM before "
    "the command's end (hgs run and hgs commission first ramp or cut their torque out and send a zero frame; an "
    "interrupted command says in its last line what it did and keeps what it has: the trial folder, the "
    "commissioning report marked interrupted; hgs emulate without --duration ends only so), 141 the "
    "output's reader went away (a closed pipe)."
)
