"""``hgs commission``: the guided routine for the day a rig is wired.

It checks, against the connected steering unit (or the emulated one), what the config
assumes about it: every input feed at its rate with valid frames, the torque sensor's
zero, the command → applied-torque latency, the sign and scale of the motor torque
(against the plant model's wheel response) and the wheel angle's sign, and writes a
report keyed by the unit profile and the config's hash. Modules:

=============  ==============================================================
``link``       the 120 Hz loop on the bus: frames judged, torque sent through the
               limiter and the independent output checker
``checks``     the checks, pure functions of what the link recorded
``routine``    the steps in order
``operator``   the person at the rig: console prompts, or the emulated operator
``report``     the report's key, folder, JSON and plot; the passed-report look-up
=============  ==============================================================

May import: ``core``, ``protocol``, ``configuration``, ``recording``, ``sim`` (the emulated unit), ``canbus`` (the bus), ``logs``.
"""

from .report import DEFAULT_ROOT, commissioning_warning, config_hash, key_folder, passed_report, unit_name

__all__ = ["DEFAULT_ROOT", "commissioning_warning", "config_hash", "key_folder", "passed_report", "unit_name"]
