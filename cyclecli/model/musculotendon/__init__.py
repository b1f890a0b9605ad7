"""Hill-type musculotendon model (Zajac 1989; Schutte et al. 1993): one home per part.

* :mod:`~cyclecli.model.musculotendon.curves`: the reference. The normalised curves in plain numpy, each with
  its equation and source (Thelen 2003 closed forms; SIMM / Schutte 1993 splines with OpenSim's knots;
  force-velocity; tendon; pennation), and their constants :class:`HillCurves` / :class:`CurveSet`.
* :mod:`~cyclecli.model.musculotendon.parameters`: the layouts of the two packed tables the compiled code reads
  (per-muscle columns ``MP_*``, curve-parameter slots ``C_*``) and :func:`pack_muscle_parameters`.
* :mod:`~cyclecli.model.musculotendon.data`: the model data (the muscle data file's parameter tables
  :class:`MuscleSet` and curve record :func:`load_hill_curves`) and :func:`model_curve_parameters`, the one
  place where the compiled model takes its curve constants.
* :mod:`~cyclecli.model.musculotendon.kernels`: the compiled scalar route (undamped limit, result records,
  equilibrium).
* :mod:`~cyclecli.model.musculotendon.simd`: the compiled branch-free loop of the default right-hand side.
* :mod:`~cyclecli.model.musculotendon.equilibrium`: initial fibre lengths.
* :mod:`~cyclecli.model.musculotendon.power`: power sign rule and positive / negative work.
* :mod:`~cyclecli.model.musculotendon.experimental`: analytic fibre-velocity slopes (read only by the experimental
  ROS2/ETDRK4 integrators) and the backward-Euler fibre step (used by no integrator); not imported here.

The two compiled variants (scalar and SIMD) are tested against the numpy reference on every branch
(tests/test_model_musculotendon_reference.py). This package namespace offers the public names of the modules
above (except the experimental one) for interactive use and docs; code inside cyclecli imports the modules.
"""

from cyclecli.model.musculotendon.curves import (
    SIMM_ACTIVE_FL_KNOTS,
    SIMM_PASSIVE_FL_KNOTS,
    SIMM_TENDON_KNOTS,
    SIMM_TENDON_STRAIN_AT_F0,
    CurveSet,
    HillCurves,
    active_force_length,
    fiber_force_norm,
    force_velocity,
    passive_force_length,
    pennation_cosine,
    tendon_force_length,
    tendon_strain_from_force,
)
from cyclecli.model.musculotendon.data import (
    DEFAULT_DATA_FILE,
    MuscleSet,
    ParameterSet,
    load_hill_curves,
    model_curve_parameters,
)
from cyclecli.model.musculotendon.equilibrium import equilibrium_fiber_lengths
from cyclecli.model.musculotendon.kernels import (
    fiber_velocity_norm,
    musculotendon_outputs,
    project_onto_hard_stop,
    spline_packed,
    tendon_force_and_fiber_velocity,
    tendon_force_and_fiber_velocity_one,
)
from cyclecli.model.musculotendon.parameters import (
    C_DAMPING,
    C_KIND,
    C_VMAX,
    MP_OPTIMAL_FIBER_LENGTH,
    MP_PEAK_FORCE,
    MP_TENDON_SLACK_LENGTH,
    MP_THICKNESS,
    N_MUSCLE_PARAMS,
    muscle_table_from_set,
    pack_muscle_parameters,
)
from cyclecli.model.musculotendon.power import fiber_power_W, musculotendon_power_W, positive_negative_work_J
from cyclecli.model.musculotendon.simd import (
    EXP_POLY_RANGE,
    exp_poly,
    tendon_forces_and_fiber_velocities_into,
    tendon_forces_and_fiber_velocities_simd,
)

__all__ = [
    "SIMM_ACTIVE_FL_KNOTS", "SIMM_PASSIVE_FL_KNOTS", "SIMM_TENDON_KNOTS", "SIMM_TENDON_STRAIN_AT_F0", "CurveSet",
    "HillCurves", "active_force_length", "fiber_force_norm", "force_velocity", "passive_force_length",
    "pennation_cosine", "tendon_force_length", "tendon_strain_from_force",
    "DEFAULT_DATA_FILE", "MuscleSet", "ParameterSet", "load_hill_curves", "model_curve_parameters",
    "equilibrium_fiber_lengths",
    "fiber_velocity_norm", "musculotendon_outputs", "project_onto_hard_stop", "spline_packed",
    "tendon_force_and_fiber_velocity", "tendon_force_and_fiber_velocity_one",
    "C_DAMPING", "C_KIND", "C_VMAX", "MP_OPTIMAL_FIBER_LENGTH", "MP_PEAK_FORCE", "MP_TENDON_SLACK_LENGTH",
    "MP_THICKNESS", "N_MUSCLE_PARAMS", "muscle_table_from_set", "pack_muscle_parameters",
    "fiber_power_W", "musculotendon_power_W", "positive_negative_work_J",
    "EXP_POLY_RANGE", "exp_poly", "tendon_forces_and_fiber_velocities_into", "tendon_forces_and_fiber_velocities_simd",
]
