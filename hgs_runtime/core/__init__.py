"""The control step and its phases: pure, deterministic, compiled in the compiled build.

``step`` chains the phases (``feeds`` drain → ``lane`` errors → ``host`` request → ``guidance``
law → ``watchdog`` → ``supervisor`` → ``lifecycle`` → ``command``: ``limits`` then the
independent ``checker``) over ``frames`` and the sign conventions of ``conventions``. Nothing
here reads a clock, a bus, a file or a global; the shells (live loop, lock-step simulation,
replay) call the same ``step``.

May import: ``protocol`` (codecs, integrity, datagrams) and ``course`` (the centreline's
projection), nothing else of the package.

Still to move out: the envelope and lifecycle parsers of ``checker`` and ``lifecycle`` read
their YAML through the configuration's loader (tests/test_rooms.py names them).
"""
