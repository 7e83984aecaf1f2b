"""The person at the rig, as the routine talks to them: a console, or a script.

:class:`ConsoleOperator` asks on the terminal (``--yes`` answers every confirmation
itself, for scripts) and, while torque is applied, watches the keyboard: any key
aborts the pulses. :class:`EmulatedOperator` stands for the operator at the emulated
unit: it confirms and turns the emulated wheel to the left when asked, by a
``driver-turn`` injection into the emulator's node.
"""

from __future__ import annotations

import contextlib
import select
import sys
from typing import Callable, Iterator

from ..sim.node import Injection, PlantNode

TURN_TORQUE_NM = 1.0  # the emulated operator's hand on the wheel
TURN_S = 1.0


class ConsoleOperator:
    """Prompts on the terminal; ``yes`` confirms without asking."""

    def __init__(self, *, yes: bool, say: Callable[[str], None] | None = None, stdin=None) -> None:
        self.yes = yes
        self.say = say or (lambda text: print(text, file=sys.stderr, flush=True))
        self.stdin = stdin if stdin is not None else sys.stdin

    def confirm(self, question: str) -> bool:
        """True when the operator says yes (Enter or y); ``--yes`` says it for them."""
        if self.yes:
            self.say(f"{question} [--yes]")
            return True
        self.say(f"{question} [Enter: yes, n: no]")
        try:
            answer = self.stdin.readline()
        except (OSError, ValueError):
            return False
        if not answer:  # end of input: nobody there to confirm
            return False
        return answer.strip().lower() in ("", "y", "yes")

    def turn_left(self) -> None:
        self.say("Turn the steering wheel to the LEFT by about 10-20°, then let go.")

    @contextlib.contextmanager
    def watching_keys(self) -> Iterator[Callable[[], str | None]]:
        """A poll that returns "key pressed" once any key was pressed (a terminal only)."""
        stream = self.stdin
        if self.yes or not _is_tty(stream):
            yield lambda: None
            return
        import termios
        import tty

        fd = stream.fileno()
        saved = termios.tcgetattr(fd)
        tty.setcbreak(fd)

        def poll() -> str | None:
            ready, _, _ = select.select([stream], [], [], 0)
            if ready:
                stream.read(1)
                return "a key was pressed"
            return None

        try:
            yield poll
        finally:
            termios.tcsetattr(fd, termios.TCSADRAIN, saved)


def _is_tty(stream) -> bool:
    try:
        return stream.isatty()
    except (AttributeError, ValueError):
        return False


class EmulatedOperator:
    """The operator of the emulated unit: confirms, and turns its wheel left when asked."""

    def __init__(self, *, node: PlantNode, console: ConsoleOperator) -> None:
        self.node = node
        self.console = console
        self.say = console.say

    def confirm(self, question: str) -> bool:
        return self.console.confirm(question)

    def turn_left(self) -> None:
        self.say(f"The emulated driver turns the wheel to the left ({TURN_TORQUE_NM:+.1f} N·m for {TURN_S:g} s).")
        start = self.node.t + 0.05
        self.node.inject(Injection("driver-turn", start, TURN_S, TURN_TORQUE_NM))

    def watching_keys(self):
        return self.console.watching_keys()
