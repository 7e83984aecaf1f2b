"""The CAN bus at the edge: opening the configured python-can bus, and the adapters it may be.

``adapters`` knows the CAN interfaces python-can can use here, what the common adapters need,
why a bus did not open (:class:`~.adapters.BusOpenError`, one line), and opens the config's bus
with the kernel's receive filters (:func:`~.adapters.open_bus`). The live loop, the emulator,
commissioning and playback open their bus here.

May import: ``configuration`` (the interfaces a config may name).
"""
