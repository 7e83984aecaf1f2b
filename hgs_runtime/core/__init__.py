"""The control step and its phases: pure, deterministic, compiled in the compiled build.

``step`` chains the phases (``feeds`` drain → ``lane`` errors → ``host`` request → ``guidance``
law → ``watchdog`` → ``supervisor`` → ``lifecycle`` → ``command``: ``limits`` then the
independent ``checker``) over ``frames`` and the sign conventions of ``conventions``. Nothing
here reads a clock, a bus, a file or a global; the shells (live loop, lock-step simulation,
replay) call the same ``step``.

May import: ``protocol`` (codecs, integrity, datagrams) and ``course`` (the centreline's
projection), nothing else of the package.

Nothing here reads a file: a unit's envelope and lifecycle come parsed by the configuration
package (its profiles and unit_lifecycle modules).
"""
