"""The protocol's one error type: a mapping, a scheme or a DBC that does not fit, at a config key.

It lives in a module of its own, importing nothing, so that every protocol module (the mapping,
the integrity schemes, the DBC loader) can raise it without importing one another.
"""

from __future__ import annotations


class ProtocolError(ValueError):
    """A mapping that does not fit the DBC, at the config key ``key``.

    ``message`` (also the exception's text) reads "<what was expected>, got <what was
    found>": the config loader reports it as "<file>: <key>: expected <message>".
    ``expected`` and ``got`` are its two parts."""

    def __init__(self, key: str, expected: str, got: str):
        self.key = key
        self.expected = expected
        self.got = got
        self.message = f"{expected}, got {got}"
        super().__init__(self.message)
