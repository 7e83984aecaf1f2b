"""The live shell: the 120 Hz loop on a python-can bus and a whole live run.

``loop`` keeps absolute deadlines around the core's ``step`` and writes each command frame;
``session`` runs a whole live trial (the embedded emulator, the recorder, signals, the summary).
The bus itself is opened by :mod:`hgs_runtime.canbus`.

May import: ``core``, ``protocol``, ``configuration``, ``canbus``, ``recording``, ``netfeed``, ``sim`` (the
embedded emulator), ``commission`` (a unit's commissioning state), ``logs``.
"""
