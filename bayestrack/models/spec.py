"""The model of a run: the person shape, the observation model and the scene prior,
resolved once (defaults, then a method's declared differences, then ``--config`` and
``--set``) and handed to whichever engine runs (see :mod:`bayestrack.settings`)."""
from __future__ import annotations

from dataclasses import dataclass, field

from bayestrack.models.observation import ObservationModel
from bayestrack.models.priors import ScenePrior
from bayestrack.models.shape import PersonShape

__all__ = ["ModelSpec", "COUNTING_MODEL"]

#: Where the model of the engines that sample people in and out (``rjmcmc``,
#: ``pf``) differs from :class:`ModelSpec`'s defaults (the first paper's), as dotted
#: keys below ``model``:
#:
#: - the robust loss: pixels the cylinder cannot explain (arms, bags, mixed pixels,
#:   a person shorter than the model) would otherwise pay for an extra person, or
#:   keep a short one from being born;
#: - a distance weight of 1 instead of 0.01: with the count unknown, two overlapping
#:   cylinders must be a worse explanation of one broad person than one cylinder
#:   (beta = 1 costs ~300 nats for two people 0.45 m apart, small beside the
#:   thousands a real person's pixels are worth, and ~9000 for a "split" person
#:   0.13 m apart; chosen on simulations with model mismatch).
#:
#: ``map``, ``batch`` and ``ensemble`` take the robust loss too
#: (:data:`~bayestrack.inference.map_engine.MAP_MODEL`), not the distance weight.
#: ``pf`` gives the same figures with either distance weight (MOTP 0.036 m, 4 seeds,
#: 6 people).
COUNTING_MODEL = {"observation.loss": "robust", "prior.beta": 1.0}


@dataclass(frozen=True)
class ModelSpec:
    """The three parts of the posterior every engine samples or maximises.

    Parameters
    ----------
    shape : PersonShape, optional
        :class:`PersonShape`, the geometry drawn for each person.
    observation : ObservationModel, optional
        :class:`ObservationModel`, the depth likelihood (noise, loss).
    prior : ScenePrior, optional
        :class:`ScenePrior`, the box, distance, temporal and count priors.
    """

    shape: PersonShape = field(default_factory=PersonShape)
    observation: ObservationModel = field(default_factory=ObservationModel)
    prior: ScenePrior = field(default_factory=ScenePrior)
