"""What the runtime reads at start-up, validated: every file a config names, and nothing else reads one.

``yamlfile`` is the one YAML loader (every value checked and every error worded by
:mod:`hgs_runtime.values`); ``settings`` the config schema, presets and ``--set`` overrides
(:func:`~.settings.load_config`); ``profiles`` the steering-unit profiles (``config/units/``) and
their safe envelope; ``unit_lifecycle`` a profile's lifecycle section; ``dbc_files`` the DBC files
(the runtime's own, strictly; vendor files as published); ``course_file`` and ``course_csv`` the
course files; ``simfiles`` the plant and driver parameter files; ``can_interfaces`` the CAN
interfaces a config may name; ``params`` turns a loaded config into the step's parameters (DBC,
course, presets, the command signal's checks: :func:`~.params.build_params`); ``startup`` the
frozen bundle every shell starts from (:func:`~.startup.start_up`).

May import: ``core``, ``protocol``, ``course``, ``values``, ``files``, ``logs``; never a shell (live,
sim, replay, commission, cli).
"""
