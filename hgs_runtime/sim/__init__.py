"""Simulation: the vehicle and steering plant, the driver model, the plant as a CAN node.

``plant`` (vehicle and steering dynamics, chapter 2 of the thesis) and ``driver`` (the driver
model and its conditions), their parameters read by :mod:`hgs_runtime.configuration.simfiles`; ``node`` the
plant as a CAN node (steering unit and simulator, fault injection); ``unit`` a unit's own
state machine; ``emulator`` the node on a bus beside the live loop; ``lockstep`` the control
step, plant and driver in lock-step without a bus; ``simulate`` whole simulated runs
(``hgs sim``, ``hgs emulate``).

May import: ``core``, ``protocol``, ``course``, ``configuration``, ``values``, ``recording``, ``netfeed``, ``canbus`` (the emulator's bus), ``progress``, ``logs``.
"""
