"""Trial folders: what a run writes, and the trace a dead process leaves in them.

``recorder`` writes the CAN log, the cycle records, the resolved config and the manifest;
``crashtrace`` routes ``faulthandler`` into the folder and names a death in its manifest when
the trial is next read.

May import: ``core``, ``protocol``, ``configuration``, ``files``, ``logs``, the package's ``__version__``.
"""
