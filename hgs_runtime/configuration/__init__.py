"""What the runtime reads at start-up, validated: the config, unit profiles, the step's parameters.

``yamlfile`` is the one YAML loader and the one error class (a message naming file, key and
what was expected); ``settings`` is the config schema, presets and ``--set`` overrides
(:func:`~.settings.load_config`); ``profiles`` the steering-unit profiles (``config/units/``);
``params`` turns a loaded config into the step's parameters (DBC, course, presets, the command
signal's checks: :func:`~.params.build_params`).

May import: ``core``, ``protocol``, ``course``, ``files``, ``logs``; never a shell (live, sim, replay,
commission, cli).
"""
