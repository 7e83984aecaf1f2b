"""The recording options (``--out``, ``--can-log``, the ids, ``--no-record``) as a :class:`Recording`."""

from __future__ import annotations

import sys
from pathlib import Path

from ..recording.recorder import Recording, default_trial_dir


def recording_from_args(args) -> Recording | None:
    """The trial to record, or None with ``--no-record``; the folder defaults to
    ``trials/<time>[-<participant>-<condition>-<trial>]``."""
    if getattr(args, "no_record", False):
        return None
    folder = Path(args.out) if args.out else default_trial_dir(args.participant, args.condition_id, args.trial)
    ids = {"participant": args.participant, "condition": args.condition_id, "trial": args.trial}
    return Recording(folder, can_log=args.can_log, ids=ids, argv=list(sys.argv))
