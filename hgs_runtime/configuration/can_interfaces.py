"""The CAN interfaces a config's ``bus.interface`` may name: python-can's own and its plug-ins'.

python-can is imported only when the list is asked for. Its interface modules log warnings
when their vendor library is missing; :func:`collected_can_warnings` keeps them (the live
shell makes them part of why a bus did not open) instead of printing loose lines.
"""

from __future__ import annotations

import logging
from contextlib import contextmanager
from typing import Iterator


@contextmanager
def collected_can_warnings() -> Iterator[list[str]]:
    """The messages python-can's loggers emit meanwhile, kept instead of printed."""
    messages: list[str] = []

    class Collect(logging.Handler):
        def emit(self, record: logging.LogRecord) -> None:
            messages.append(record.getMessage())

    logger = logging.getLogger("can")
    handler = Collect(logging.WARNING)
    old_propagate = logger.propagate
    logger.addHandler(handler)
    logger.propagate = False
    try:
        yield messages
    finally:
        logger.removeHandler(handler)
        logger.propagate = old_propagate


def valid_interfaces() -> list[str]:
    """python-can's interface names (its built-in ones and those of installed plug-ins), sorted."""
    with collected_can_warnings():
        import can.interfaces

        return sorted(can.interfaces.VALID_INTERFACES)
