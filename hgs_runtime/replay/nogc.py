"""The cyclic garbage collector paused while millions of acyclic tuples are made."""

from __future__ import annotations

import gc
from contextlib import contextmanager


@contextmanager
def gc_paused():
    """No cyclic garbage collection inside the block (frame tuples, cycle lists and records
    hold no cycles; without the pause the collector would walk them again and again)."""
    was = gc.isenabled()
    gc.disable()
    try:
        yield
    finally:
        if was:
            gc.enable()
