"""The live shell: the 120 Hz loop on a python-can bus, a whole live run, the CAN adapters.

``loop`` keeps absolute deadlines around the core's ``step`` and writes each command frame;
``session`` runs a whole live trial (the embedded emulator, the recorder, signals, the summary);
``adapters`` knows the CAN interfaces python-can can use here and why a bus did not open.

May import: ``core``, ``protocol``, ``configuration``, ``recording``, ``netfeed``, ``sim`` (the
embedded emulator), ``commission`` (a unit's commissioning state), ``logs``.
"""
