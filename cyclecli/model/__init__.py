"""The forward-dynamic bicycle-rider model of Neptune & Hull (1998).

Entry points (docs/design.md section 4): :func:`load_model`, :class:`ExcitationPattern`, :func:`simulate`,
:func:`simulate_batch`. Submodules are imported on first use of a name, so ``import cyclecli.model`` does no work.
"""

from __future__ import annotations

import importlib

_EXPORTS = {
    "load_model": "cyclecli.model.model",
    "BicycleRiderModel": "cyclecli.model.model",
    "ExcitationPattern": "cyclecli.model.excitation",
    "simulate": "cyclecli.model.simulate",
    "simulate_batch": "cyclecli.model.batch",
    "SimulationResult": "cyclecli.model.simulate",
    "BatchResult": "cyclecli.model.batch",
    "StateLayout": "cyclecli.model.layout",
}

__all__ = sorted(_EXPORTS)


def __getattr__(name):
    if name in _EXPORTS:
        return getattr(importlib.import_module(_EXPORTS[name]), name)
    raise AttributeError(f"module 'cyclecli.model' has no attribute {name!r}")
