"""The registry of inference methods, by the names the command line uses.

A :class:`Method` is one generic adapter around an engine class that follows the
:class:`~bayestrack.inference.base.Engine` protocol (built from a scene model, its
configuration dataclass and a generator; ``run(frames, people)`` yields one
:class:`~bayestrack.inference.base.FrameEstimate` per frame).  The method resolves
the run's settings once (:mod:`bayestrack.settings`: the model spec and the engine
configuration), builds the scene model from the spec and the engine from the model,
and turns the estimates into the rows commands write, frame by frame:

- ``detect(rec, frames, people=None, rng=None, settings=None, **options)``: rows are
  dicts with ``x, y`` and optionally ``score``;
- ``track(...)``: rows are dicts with ``id, x, y`` and optionally
  ``sxx, sxy, syy, score``;
- ``count(...)``: one row ``{"n": k, "p": array}`` where ``p[k]`` is the posterior
  probability of k people in view (``p`` is ``None`` for an engine without a count
  posterior, ``n`` is then the number of its people in view, by the count
  posterior's rule, :meth:`RJMCMC.in_view <bayestrack.inference.rjmcmc.RJMCMC.in_view>`).

Keyword ``options`` are settings by name (``n_chains=2``, ``loss="robust"``, or dotted
keys as ``**{"model.prior.beta": 1.0}``), checked like ``--set``.  Engines register
themselves with :func:`register` in their own module; the registry imports those
modules lazily so that ``bayestrack --help`` stays fast.
"""
from __future__ import annotations

import importlib
from collections.abc import Callable, Iterable, Iterator, Mapping
from dataclasses import dataclass, field

import numpy as np

from bayestrack.errors import UsageError

__all__ = ["Method", "register", "get_method", "available_methods", "count_row"]

# Method name -> module that registers it on import.
_PROVIDERS = {
    "map": "bayestrack.inference.map_engine",
    "batch": "bayestrack.inference.batch",
    "rjmcmc": "bayestrack.inference.rjmcmc",
    "ensemble": "bayestrack.inference.ensemble",
    "pf": "bayestrack.inference.particle",
    "pointcloud": "bayestrack.pointcloud.method",
}

FrameRows = Iterator[tuple[int, list[dict]]]
ROLES = ("detect", "track", "count")


def count_row(estimate) -> dict:
    """The count table's row of a :class:`FrameEstimate`: the posterior's most probable
    count and the probabilities where the engine has a count posterior, else its number
    of people in view (``estimate.seen``, where :meth:`Method.estimates` set it with
    ``in_view``), else its number of people.

    Parameters
    ----------
    estimate : bayestrack.inference.base.FrameEstimate
        One frame's estimate.

    Returns
    -------
    dict
        ``n`` (int) and ``p`` (array of count probabilities, or ``None``).
    """
    post = estimate.posterior
    if post is not None and post.count_probs is not None:
        p = np.asarray(post.count_probs, dtype=float)
        return {"n": int(np.argmax(p)), "p": p}
    if estimate.seen is not None:
        return {"n": int(np.count_nonzero(estimate.seen)), "p": None}
    return {"n": int(estimate.n), "p": None}


@dataclass(frozen=True)
class Method:
    """A registered method: one engine behind the generic adapter (module docstring).

    Parameters
    ----------
    name, description : str
        What the command line calls it and says of it.
    engine : callable
        The engine class, called ``engine(model, config, rng)`` with the
        :class:`~bayestrack.models.SceneModel` of the resolved model spec (with
        ``uses_model=False``: the recording), the resolved configuration and a
        ``numpy.random.Generator``.
    config : callable
        Callable returning the engine's default configuration (a dataclass).
    roles : tuple of str, optional
        What the engine does natively (``detect``, ``track``, ``count``); every method
        can produce all three tables, the others derived from its estimates.
    model_defaults : Mapping of str to object, optional
        Where the engine's default model differs from :class:`ModelSpec`'s, dotted
        keys below ``model`` (``{"observation.loss": "robust"}``); the engine's
        docstring says why.  Shown by ``bayestrack config`` and the comparison table.
    moving_model_defaults : Mapping of str to object, optional
        Where the engine's default model on a moving rig differs further, applied
        after ``model_defaults`` when the recording has odometry (before
        ``--config``/``--set``, which still override them); the engine's docstring
        says why.
    uses_model : bool, optional
        ``False`` for a method without a scene model (``pointcloud``).
    moving : bool, optional
        Whether the engine runs on a moving rig (a recording with odometry): each
        frame's cameras, motion in the world frame.  Others are refused there.
    """

    name: str
    description: str
    engine: Callable
    config: Callable[[], object]
    roles: tuple[str, ...] = ("track",)
    model_defaults: Mapping[str, object] = field(default_factory=dict)
    moving_model_defaults: Mapping[str, object] = field(default_factory=dict)
    uses_model: bool = True
    moving: bool = False

    def can(self, role: str) -> bool:
        """Whether the engine does ``role`` natively."""
        return role in self.roles

    # -- settings --------------------------------------------------------------------
    def default_settings(self, moving: bool = False):
        """The :class:`~bayestrack.settings.Settings` of this method before any
        ``--config`` or ``--set``; ``moving``: on a moving rig (with
        :attr:`moving_model_defaults`)."""
        from bayestrack.models.spec import ModelSpec
        from bayestrack.settings import Settings, apply_settings

        model = None
        if self.uses_model:
            defaults = [*self.model_defaults.items(),
                        *(self.moving_model_defaults.items() if moving else ())]
            model = apply_settings(ModelSpec(), defaults)
        return Settings(model, self.config())

    def settings(self, assignments: Iterable[tuple[str, object]] = (), base=None,
                 moving: bool = False, **options):
        """The settings of a run: ``base`` (default :meth:`default_settings` of a
        ``moving`` rig or not) with the ``(key, value)`` ``assignments`` and then the
        keyword ``options`` applied."""
        from bayestrack.settings import apply_settings

        base = self.default_settings(moving) if base is None else base
        return apply_settings(base, [*assignments, *options.items()])

    # -- running ---------------------------------------------------------------------
    def build(self, rec, settings=None, rng=None):
        """The engine of this method on recording ``rec`` with ``settings``."""
        from bayestrack.random import as_generator

        moving = getattr(rec, "moving", False)
        settings = self.default_settings(moving) if settings is None else settings
        if moving and not self.moving:
            able = [m for m in available_methods() if get_method(m).moving]
            raise UsageError(f"method {self.name!r} cannot run on a moving rig (the recording "
                             f"has odometry); methods that can: {', '.join(able)}",
                             field="--method")
        if self.uses_model:
            from bayestrack.models import SceneModel

            target = SceneModel.from_spec(rec, settings.model)
        else:
            target = rec
        return self.engine(target, settings.engine, as_generator(rng))

    def independent_frames(self, role: str, settings=None) -> bool:
        """Whether the ``role`` table's rows of a frame depend on that frame alone
        with ``settings`` (the engine's ``independent_frames(config, detect)``, which
        an engine without memory between frames declares; ``False`` without it), so
        that the frames can be split among processes (``--workers``).  Identities of
        ``track`` rows then come from :meth:`linker`, in frame order."""
        settings = self.default_settings() if settings is None else settings
        test = getattr(self.engine, "independent_frames", None)
        return bool(test is not None and test(settings.engine, detect=role == "detect"))

    def linker(self, settings=None):
        """A fresh :class:`~bayestrack.inference.base.Linker`, the one the engine gives
        its estimates identities with (engines with :meth:`independent_frames`)."""
        settings = self.default_settings() if settings is None else settings
        return self.engine.linker(settings.engine)

    def estimates(self, rec, frames, people: int | None = None, rng=None, settings=None,
                  detect: bool = False, built=None, in_view: bool = False, **options):
        """The engine's :class:`FrameEstimate` of every frame (``detect``: per-frame
        detection where the engine has it, each frame on its own).  ``built`` is an
        engine :meth:`build` made with these settings, to reuse (a Dask worker keeps
        its engine from one chunk of frames to the next); ``engine=`` stays the
        engine's configuration, as a setting.

        With ``in_view``, an estimate without a count posterior on a static rig gets
        ``seen``: which of its people the count posterior would count (inside the area
        and seen, :meth:`RJMCMC.in_view <bayestrack.inference.rjmcmc.RJMCMC.in_view>`
        on the engine's model with :class:`~bayestrack.inference.rjmcmc.RJMCMCConfig`'s
        thresholds).  A count table counts those, as ``gt_counts.csv`` does: an engine
        keeps people no camera sees (a person who walked out of the views stays at the
        area's edge in map's warm start, paid for by the count prior), and counting
        them is what made ``count --method map`` wrong on 18 frames of oak-topview's
        200-300.  (A moving rig's estimates hold only the people in view already.)"""
        if people is not None and people < 0:
            raise UsageError(f"must not be negative, got {people}", field="--people")
        settings = self.settings(base=settings, moving=getattr(rec, "moving", False),
                                 **options)
        engine = self.build(rec, settings, rng) if built is None else built
        frames = list(frames)
        run = engine.detect if detect and hasattr(engine, "detect") else engine.run
        estimates = run(frames, people)
        if getattr(rec, "moving", False) and self.uses_model:
            estimates = (in_view_estimate(rec, est, settings.model.shape)
                         for est in estimates)
        elif in_view and self.uses_model:
            estimates = _with_seen(engine, frames, estimates)
        return zip(frames, estimates)

    def detect(self, rec, frames, people=None, rng=None, settings=None, **options) -> FrameRows:
        for frame, est in self.estimates(rec, frames, people, rng, settings, detect=True,
                                         **options):
            yield frame, est.detect_rows()

    def track(self, rec, frames, people=None, rng=None, settings=None, **options) -> FrameRows:
        for frame, est in self.estimates(rec, frames, people, rng, settings, **options):
            yield frame, est.track_rows()

    def count(self, rec, frames, people=None, rng=None, settings=None, **options) -> FrameRows:
        for frame, est in self.estimates(rec, frames, people, rng, settings, in_view=True,
                                         **options):
            yield frame, [count_row(est)]


def _with_seen(engine, frames, estimates):
    """``estimates`` with ``seen`` set where they have no count posterior (see
    :meth:`Method.estimates`).  The engine's model is its ``model``, or its inner
    engine's (map's and batch's adapters)."""
    from dataclasses import replace

    from bayestrack.inference.rjmcmc import RJMCMC, RJMCMCConfig

    model = getattr(engine, "model", None)
    if model is None:
        model = getattr(getattr(engine, "engine", None), "model", None)
    judge = None
    for frame, est in zip(frames, estimates):
        post = est.posterior
        if model is not None and (post is None or post.count_probs is None):
            if judge is None:
                judge = RJMCMC(model, RJMCMCConfig())
            seen = judge.in_view(frame, est.state) if est.n else np.zeros(0, dtype=bool)
            est = replace(est, seen=seen)
        yield est


def in_view_estimate(rec, est, shape=None):
    """The people of ``est`` a moving rig's cameras see in its frame (FORMAT.md: results
    report the people in view, as robot data sets are annotated); the engine keeps
    the others in memory.

    In view as the point-cloud method's results are
    (:func:`~bayestrack.pointcloud.method.in_view`: the body and the top of the head,
    at the person's estimated height, in the image within the detector's depth range)
    and, with the model's ``shape``, seen as the annotation sees people: at least
    :data:`~bayestrack.models.moving.MIN_VISIBLE_AREA` of the model's body in that
    camera's view, neither hidden by the others of ``est`` nor behind a nearer
    measured surface (:func:`~bayestrack.models.moving.visible_area`), and not running
    off the top of the image (:func:`~bayestrack.models.moving.crown_cut`: the
    annotation needs the crown in the image, and a cut person's fitted height sinks
    until the head-top test passes).  A person
    standing behind another has a flat likelihood (no pixel tells where they are), so
    an engine keeps them from memory; they are not seen, and reporting them would be
    a false alarm against any annotation.

    Parameters
    ----------
    rec : bayestrack.io.Recording
        The moving-rig recording.
    est : bayestrack.inference.base.FrameEstimate
        The engine's estimate of one frame (every person it holds).
    shape : bayestrack.models.PersonShape, optional
        The model's body family (``None``: the view test alone).

    Returns
    -------
    bayestrack.inference.base.FrameEstimate
        The estimate of the people seen.
    """
    from bayestrack.models.moving import (MIN_VISIBLE_AREA, crown_cut, render_bodies,
                                          visible_area)
    from bayestrack.pointcloud.detection import DetectorConfig
    from bayestrack.pointcloud.method import in_view

    if not est.n:
        return est
    cfg = DetectorConfig()
    heads = est.heights if est.heights is not None else 1.6
    cameras = rec.cameras_at(est.frame)
    # Seen by the surface in view, as the annotation: its pixels within the depth
    # range, not the body's centre (someone 8.1 m away shows a front nearer than 8 m).
    near, far = (cfg.min_depth, cfg.max_depth) if shape is None else (0.0, np.inf)
    seen = np.stack([in_view([cam], est.positions, near, far, head_height=heads)
                     for cam in cameras])
    if shape is not None and seen.any():
        fitted = est.model_heights if est.model_heights is not None else est.heights
        shapes = shape.for_heights(fitted) if fitted is not None else shape.as_array(est.n)
        depths = rec.depth_frame(est.frame)
        bodies = render_bodies(cameras, shapes, est.positions)
        area = visible_area(cameras, shapes, est.positions, cfg.max_depth, depths,
                            bodies=bodies)
        seen &= (area >= MIN_VISIBLE_AREA) & ~crown_cut(cameras, shapes, est.positions,
                                                         depths, bodies=bodies)
    keep = seen.any(axis=0)
    if keep.all():
        return est
    return est.select(keep)


_REGISTRY: dict[str, Method] = {}


def register(method: Method) -> Method:
    """Add ``method`` to the registry (the modules of the engines call it on import).

    Parameters
    ----------
    method : Method
        The method; replaces any registered under the same name.

    Returns
    -------
    Method
        ``method``.
    """
    _REGISTRY[method.name] = method
    return method


def get_method(name: str) -> Method:
    """The method called ``name``; :class:`UsageError` for an unknown or unavailable one.

    Parameters
    ----------
    name : str
        The method's name (``bayestrack methods`` lists them).

    Returns
    -------
    Method
        The registered method.
    """
    if name not in _REGISTRY and name in _PROVIDERS:
        try:
            importlib.import_module(_PROVIDERS[name])
        except ModuleNotFoundError as exc:
            if not (exc.name or "").startswith(_PROVIDERS[name].rsplit(".", 1)[0]):
                raise
    if name not in _REGISTRY:
        raise UsageError(f"unknown method {name!r} (available: "
                         f"{', '.join(available_methods()) or 'none'})", field="--method")
    return _REGISTRY[name]


def available_methods() -> list[str]:
    """Names of the methods whose modules are installed.

    Returns
    -------
    list of str
        Method names, in the registry's order.
    """
    names = []
    for name, module in _PROVIDERS.items():
        try:
            importlib.import_module(module)
        except ModuleNotFoundError:
            continue
        if name in _REGISTRY:
            names.append(name)
    return names
