"""Inference engines that consume the scene model (:class:`bayestrack.models.SceneModel`).

Every engine follows one protocol (:class:`~bayestrack.inference.base.Engine`): it is
built from ``(model, config, rng)`` and ``run(frames, people=None)`` yields one
:class:`~bayestrack.inference.base.FrameEstimate` per frame, so changing the engine
is changing one name:

- :class:`MapAdapter` (:class:`MapConfig`): ``map``, per-frame dogleg MAP;
- :class:`BatchAdapter` (:class:`BatchConfig`): ``batch``, MAP over the sequence;
- :class:`RJMCMCAdapter` (:class:`RJMCMCConfig`): ``rjmcmc``, count and positions;
- :class:`EnsembleAdapter` (:class:`EnsembleTrackConfig`): ``ensemble``, emcee at a
  fixed count;
- :class:`ParticleFilterAdapter` (:class:`ParticleTrackerConfig`): ``pf``, particle
  filter on the rendered likelihood.

The adapters are thin: each wraps its engine's own class (:class:`MapEngine`,
:class:`BatchEngine`, :class:`RJMCMC`, :func:`sample_positions`,
:class:`ParticleTracker`), which remain available for engine-specific work.

Names are imported on first use (PEP 562), so importing this package stays cheap.
"""
from __future__ import annotations

import importlib

_EXPORTS = {
    "Engine": "base", "FrameEstimate": "base", "Posterior": "base",
    "SequenceResult": "base", "Linker": "base", "link": "base", "report_statures": "base",
    "MapAdapter": "map_engine", "MapConfig": "map_engine", "MapEngine": "map_engine",
    "BatchAdapter": "batch", "BatchConfig": "batch", "BatchEngine": "batch",
    "RJMCMCAdapter": "rjmcmc", "RJMCMCConfig": "rjmcmc", "RJMCMC": "rjmcmc",
    "EnsembleAdapter": "ensemble", "EnsembleTrackConfig": "ensemble",
    "EnsembleConfig": "ensemble", "sample_positions": "ensemble",
    "ParticleFilterAdapter": "particle", "ParticleTrackerConfig": "particle",
    "ParticleTracker": "particle",
    "DoglegConfig": "dogleg",
}

#: The engines by method name.
ENGINES = {"map": "MapAdapter", "batch": "BatchAdapter", "rjmcmc": "RJMCMCAdapter",
           "ensemble": "EnsembleAdapter", "pf": "ParticleFilterAdapter"}

__all__ = [*_EXPORTS, "ENGINES"]


def __getattr__(name: str):
    if name in _EXPORTS:
        module = importlib.import_module(f"bayestrack.inference.{_EXPORTS[name]}")
        return getattr(module, name)
    raise AttributeError(f"module 'bayestrack.inference' has no attribute {name!r}")


def __dir__():
    return sorted(list(globals()) + __all__)
