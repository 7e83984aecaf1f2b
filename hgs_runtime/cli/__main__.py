"""``python -m hgs_runtime.cli``: the ``hgs`` command."""

import sys

from . import main

sys.exit(main())
