"""Names vulture (``python3 -m vulture``, configured in pyproject.toml) reports as unused but that are used.

Each entry says why. Anything not listed here that vulture reports is dead code: delete it, do not list it.
"""

# ruff: noqa: B018, F821
# (vulture whitelists are bare expressions on a dummy object ``_``)

# click: overridden methods of the command group (called by click)
_.get_command
_.format_commands
# module protocol (PEP 562): lazy attribute access of the model and processing packages
_.__getattr__
_.__dir__
# __call__ of the batch evaluators and the problem: called as functions by the annealer and the worker pools
_.__call__
# ParallelBatchEvaluator.worker_pids(): used by tests/test_signals.py inside the script it runs in a subprocess
_.worker_pids
# lru_cache key argument: the cached loader is keyed by the data file's modification time
_.mtime_ns
# scipy.integrate.solve_ivp event attributes (read by scipy)
_.terminal
_.direction
# enum members selected by value from configuration files and CLI options (Enum(value))
_.DEMPSTER
_.CONSTANT_POWER
_.VISCOUS
_.RK4
_.ETDRK4
_.ROS2
_.RADAU
_.PROCESSES
_.PDF
# fields of frozen configuration records filled from TOML tables by name (cyclecli.config.from_mapping)
_.greater_trochanter
_.lateral_epicondyle
_.lateral_malleolus
_.pedal_spindle
_.crank_spindle
_.pedal_force_normal
_.pedal_force_tangential
_.inertia_model
_.fiber_length_scale
# fields of public result records (returned to API users, documented in docs/inverse-dynamics.md and
# docs/sample-data.md): part of the records even where no code of the package reads them
_.thigh_angle_rad
_.shank_angle_rad
_.foot_angle_rad
_.thigh_angular_velocity_rad_s
_.shank_angular_velocity_rad_s
_.foot_angular_velocity_rad_s
_.potential_energy_start_J
_.potential_energy_end_J
_.inseam_m
_.saddle_height_inseam_rule_m
_.ccw_moments_Nm
# pycma attributes that cyclecli.optimize.cmaes sets for pycma to read: the augmented Lagrangian without loggers
_.logger_mu_conditions
_._al
