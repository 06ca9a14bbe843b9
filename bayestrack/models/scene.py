"""The scene model: one object every inference engine consumes.

It ties together the cameras (a :class:`CameraPack`), the person shape, the observation
model (:mod:`bayestrack.models.observation`) and the priors
(:mod:`bayestrack.models.priors`), and answers the questions engines ask of a
configuration ``X`` — an (n, 2) array of ground positions, or an (n, 3) array of
positions and heights (``x, y, h``, h the top of the head, issue 19), n itself part of
the state:

- ``log_likelihood(X, frame)``, ``log_prior(X)``, ``log_posterior(X, frame)``;
- ``residuals(X, frame)`` and ``jacobian(X, frame)``, the least-squares form whose
  half squared norm is the negative log-posterior (up to a constant), for dogleg;
- ``renderer(frame)``, the incremental z-buffer (:class:`SceneRenderer`) set to a frame,
  for samplers that price one move at a time;
- ``occupancy(frame)``, the data-driven proposal over the ground.

``frame`` is a frame index of the model's recording or an :class:`Observation`.

Positions without heights are people of the model's :class:`PersonShape` (its
height), and their prior has no height term; with heights, each person's shape is
:func:`~bayestrack.models.shape.shapes_for_heights` of it and the prior includes the
height prior (``ScenePrior.height``).
"""
from __future__ import annotations

import copy
from collections import OrderedDict
from collections.abc import Sequence
from dataclasses import replace

import numpy as np

from bayestrack.geometry import Rig
from bayestrack.models.observation import (Observation, ObservationModel, empty_scene_depth,
                                          person_entry_depth)
from bayestrack.models.occupancy import (CLEARANCES, HeightMap, OccupancyMap, free_above,
                                         height_map, occupancy_map, point_heights)
from bayestrack.models.priors import (ScenePrior, box_residuals, distance_residuals,
                                      scene_prior_energy)
from bayestrack.models.shape import PersonShape
from bayestrack.render import kernels
from bayestrack.render.pack import CameraPack, SceneRenderer

__all__ = ["SceneModel", "subsample", "auto_level"]


def subsample(image: np.ndarray | None, level: int) -> np.ndarray | None:
    """Every ``2^level``-th pixel of an image (the pixels :meth:`Camera.pyramid_level`
    keeps: pixel u' of the level is pixel ``2^level u'`` of the image, same ray).
    No blur: averaging depth across an edge or a missing pixel would invent surfaces.

    Parameters
    ----------
    image : numpy.ndarray or None
        The image.
    level : int
        The pyramid level.

    Returns
    -------
    numpy.ndarray or None
        The subsampled image (``image`` itself at level 0 or for ``None``).
    """
    if image is None or level == 0:
        return image
    s = 2 ** level
    return np.ascontiguousarray(image[::s, ::s])


def auto_level(rig: Rig, max_width: int = 100) -> int:
    """The first pyramid level at which every camera is at most ``max_width`` pixels
    wide (level 2 for 376x240 cameras, 1 for 188x120).

    Parameters
    ----------
    rig : bayestrack.geometry.Rig
        The cameras.
    max_width : int, optional
        Widest image, pixels.

    Returns
    -------
    int
        The level.
    """
    level = 0
    while max(-(-c.width // 2 ** level) for c in rig.cameras) > max_width:
        level += 1
    return level


class SceneModel:
    """Generative model of the depth images of people standing in a rig's area.

    Parameters
    ----------
    rig : bayestrack.geometry.Rig
        The cameras and the area.
    shape : PersonShape, optional
        The person geometry.
    observation : ObservationModel, optional
        The depth likelihood.
    prior : ScenePrior, optional
        The scene priors.
    backgrounds : sequence of numpy.ndarray or None, optional
        Per-camera background depth (default: the ground plane).
    recording : bayestrack.io.Recording, optional
        Where frames are read from.
    cache_frames : int, optional
        Observations kept in memory.
    motion : bayestrack.models.moving.RigMotion, optional
        A moving rig's per-frame poses (``rig`` then holds the cameras' mountings on
        the base).
    level : int, optional
        The pyramid level of ``rig`` (the mountings are subsampled to match).
    """

    def __init__(self, rig: Rig, shape: PersonShape = PersonShape(),
                 observation: ObservationModel = ObservationModel(),
                 prior: ScenePrior = ScenePrior(),
                 backgrounds: Sequence[np.ndarray | None] | None = None,
                 recording=None, cache_frames: int = 8, motion=None, level: int = 0):
        self.rig = rig
        self.area = rig.area
        self.shape = shape
        self.observation_model = observation
        self.prior = prior
        self.pack = CameraPack(rig)
        self.backgrounds = list(backgrounds) if backgrounds is not None else [None] * len(rig)
        self.empty = empty_scene_depth(self.pack, self.backgrounds, observation.depth_range)
        self.recording = recording
        self._person_depth_cache = None
        self._cache: OrderedDict[int, Observation] = OrderedDict()
        self._cache_frames = cache_frames
        self._renderer: SceneRenderer | None = None
        self._renderer_obs: Observation | None = None
        # A moving rig (a RigMotion): ``rig`` holds the mountings at pyramid ``level``,
        # the pack is posed per frame in place (render.posing) and the empty scene
        # is that frame's (models.moving).
        self.motion = motion
        self.level = int(level)
        self._mounts = CameraPack(rig) if motion is not None else None
        self._posed: int | None = None

    @property
    def posed_frame(self) -> int | None:
        """The frame a moving rig is posed at (``None``: not posed at a frame)."""
        return self._posed

    @property
    def moving(self) -> bool:
        """Whether the rig moves: cameras and empty scene change with the frame."""
        return self.motion is not None

    def place(self, pose, empty: np.ndarray | None = None) -> None:
        """Pose a moving rig's cameras with the base at ``pose = (x, y, yaw)``, with
        flat empty-scene depth ``empty`` (default: the ground plane alone)."""
        from bayestrack.render.posing import pose_pack

        pose_pack(self.pack, self._mounts, pose)
        self.empty = empty if empty is not None else \
            empty_scene_depth(self._mounts, [None] * len(self.rig),
                              self.observation_model.depth_range)
        self._posed = None
        self._person_depth_cache = None  # the rays moved

    def pose(self, frame: int, empty: np.ndarray | None = None) -> None:
        """Pose a moving rig at ``frame``: its odometry's pose and, unless ``empty``
        is given, that frame's empty scene (:class:`~bayestrack.models.moving.RigMotion`).
        Nothing happens on a static rig or when already posed there."""
        if self.motion is None or (self._posed == int(frame) and empty is None):
            return
        if empty is None:
            bgs = [subsample(b, self.level) for b in self.motion.backgrounds(frame)]
            # The ground depth does not change as the base moves on the floor: the
            # mountings' own.
            empty = empty_scene_depth(self._mounts, bgs, self.observation_model.depth_range)
        self.place(self.motion.pose(frame), empty)
        self._posed = int(frame)

    @classmethod
    def from_recording(cls, recording, shape: PersonShape = PersonShape(),
                       observation: ObservationModel = ObservationModel(),
                       prior: ScenePrior = ScenePrior(), **kwargs) -> "SceneModel":
        """The model of a recording: its rig, each camera's empty scene as
        :func:`~bayestrack.background.recording_backgrounds` finds it, and
        (unless ``observation`` has its ``sensor`` or ``estimate_noise`` is off) each
        camera's sensor noise as :func:`~bayestrack.models.noise_fit.recording_noise`
        fits it or rig.yaml fixes it."""
        # Imported here: the empty-scene estimation sits above the models (it uses the
        # point-cloud detector), and only a model of a recording needs it.
        from bayestrack.background import recording_backgrounds

        if getattr(recording, "moving", False):
            # Per-frame empty scenes (models.moving); a pixel's spread over the frames
            # of a moving camera is the scene's, not the sensor's, so the noise is
            # rig.yaml's or the observation model's.
            from dataclasses import replace

            from bayestrack.models.moving import RigMotion
            from bayestrack.models.noise_fit import SensorNoise

            if observation.sensor is None and any(c.noise is not None for c in recording.rig):
                observation = replace(observation, sensor=tuple(
                    None if c.noise is None else SensorNoise(float(c.noise[0]),
                                                             float(c.noise[1]))
                    for c in recording.rig))
            return cls(recording.rig, shape, observation, prior, None, recording,
                       motion=RigMotion(recording), **kwargs)
        backgrounds = recording_backgrounds(recording)
        if observation.sensor is None and observation.estimate_noise:
            from dataclasses import replace

            from bayestrack.models.noise_fit import recording_noise

            observation = replace(observation,
                                  sensor=tuple(recording_noise(recording, backgrounds)))
        return cls(recording.rig, shape, observation, prior, backgrounds, recording, **kwargs)

    @classmethod
    def from_spec(cls, recording, spec, **kwargs) -> "SceneModel":
        """The model of a recording with the shape, observation model and prior of a
        :class:`~bayestrack.models.spec.ModelSpec` (the one posterior of a run)."""
        return cls.from_recording(recording, spec.shape, spec.observation, spec.prior,
                                  **kwargs)

    @property
    def spec(self):
        """The :class:`~bayestrack.models.spec.ModelSpec` of this model."""
        from bayestrack.models.spec import ModelSpec

        return ModelSpec(self.shape, self.observation_model, self.prior)

    def with_shape(self, shape: PersonShape) -> "SceneModel":
        """The same model (rig, observation model, prior, recording and its cached
        frames) drawing people with ``shape``: e.g. map's fitted girth
        (:meth:`~bayestrack.inference.map_engine.MapEngine.fit_girth`), so that
        another engine evaluates the posterior map found.

        Parameters
        ----------
        shape : PersonShape
            The person shape.

        Returns
        -------
        SceneModel
            This model, or a shallow copy with ``shape`` and its own renderer.
        """
        if shape == self.shape:
            return self
        other = copy.copy(self)
        other.shape = shape
        other._renderer = None
        other._renderer_obs = None
        return other

    def with_loss(self, loss: str) -> "SceneModel":
        """The same model (rig, shape, prior, recording and its cached frames) pricing
        pixels with ``loss``: a frame is prepared alike whatever the loss (it sets
        only how a residual is priced), so the frames' cache is shared.

        Parameters
        ----------
        loss : {"gaussian", "robust"}
            The per-pixel loss (:attr:`ObservationModel.loss
            <bayestrack.models.ObservationModel.loss>`).

        Returns
        -------
        SceneModel
            This model, or a shallow copy with that loss and its own renderer.
        """
        if loss == self.observation_model.loss:
            return self
        other = copy.copy(self)
        other.observation_model = replace(self.observation_model, loss=loss)
        other._renderer = None
        other._renderer_obs = None
        return other

    def at_level(self, level: int) -> "SceneModel":
        """The same model seen at pyramid ``level``: every camera keeps every
        ``2^level``-th pixel (:meth:`Camera.pyramid_level`), backgrounds subsampled to
        match; no recording (feed it :meth:`observe` with subsampled images)."""
        if level < 0:
            raise ValueError(f"pyramid level must not be negative, got {level}")
        cams = tuple(c.pyramid_level(level) for c in self.rig.cameras)
        return SceneModel(Rig(cams, self.area, self.rig.fps), self.shape,
                          self.observation_model, self.prior,
                          [subsample(b, level) for b in self.backgrounds],
                          motion=self.motion, level=self.level + level)

    # -- observations -------------------------------------------------------
    def observe(self, depths: Sequence[np.ndarray | None]) -> Observation:
        """Prepare one frame from per-camera depth in metres (``None``: no frame)."""
        return self.observation_model.prepare(self.pack, depths, self.empty,
                                              self._person_depth())

    def _person_depth(self) -> np.ndarray | None:
        """:func:`~bayestrack.models.observation.person_entry_depth` of the cameras as
        posed, where the likelihood needs it (``None`` elsewhere: no camera's noise
        grows with depth, or the noise is taken at the empty scene's depth)."""
        om = self.observation_model
        if om.noise_depth != "person" or not np.any(om.pixel_noise(self.pack)[1] > 0):
            return None
        if self._person_depth_cache is None:  # reset by place(), which moves the rays
            self._person_depth_cache = person_entry_depth(self.pack, self.area)
        return self._person_depth_cache

    def frame(self, frame: int | Observation) -> Observation:
        """The prepared observation of a frame index (cached), or ``frame`` itself."""
        if isinstance(frame, Observation):
            return frame
        if self.recording is None:
            raise ValueError("a frame index needs a model built with from_recording")
        key = int(frame)
        self.pose(key)
        if key in self._cache:
            self._cache.move_to_end(key)
            return self._cache[key]
        obs = self.observe(self.recording.depth_frame(key))
        self._cache[key] = obs
        if len(self._cache) > self._cache_frames:
            self._cache.popitem(last=False)
        return obs

    def renderer(self, frame: int | Observation, capacity: int | None = None,
                 shared: bool = True) -> SceneRenderer:
        """A :class:`SceneRenderer` set to ``frame``.  With ``shared`` the model's own
        renderer is reused (cheap, but one user at a time); otherwise a new one."""
        obs = self.frame(frame)
        cap = capacity or self.prior.max_people
        if not shared:
            r = SceneRenderer(self.pack, self.shape, cap)
            self.set_observation(r, obs)
            return r
        if self._renderer is None or self._renderer.capacity < cap:
            self._renderer = SceneRenderer(self.pack, self.shape, cap)
            self._renderer_obs = None
        if self._renderer_obs is not obs:
            self._renderer.active[:] = False
            self.set_observation(self._renderer, obs)
            self._renderer_obs = obs
        return self._renderer

    def set_observation(self, renderer: SceneRenderer, obs: Observation) -> None:
        """Give ``renderer`` the observation ``obs`` priced by this model's observation
        model (its loss and ``kappa``): the one place an observation is wired into a
        renderer.  The people drawn stay drawn."""
        om = self.observation_model
        renderer.set_observation(obs.obs, obs.empty, obs.weight, om.loss_code, om.kappa())

    def occupancy(self, frame: int | Observation, **kwargs) -> OccupancyMap:
        """The ground occupancy of the frame's foreground (see
        :func:`~bayestrack.models.occupancy.occupancy_map`)."""
        obs = self.frame(frame)
        return occupancy_map(self.pack, obs.raw, obs.foreground, self.area, **kwargs)

    def height_map(self, frame: int | Observation, **kwargs) -> HeightMap:
        """The plan-view height of the frame's foreground (see
        :func:`~bayestrack.models.occupancy.height_map`)."""
        obs = self.frame(frame)
        return height_map(self.pack, obs.raw, obs.foreground, self.area, **kwargs)

    def data_heights(self, frame: int | Observation, xy, **kwargs) -> np.ndarray:
        """A height (n,) for a person at each ground point ``xy`` (n, 2) from the data:
        the top of the frame's back-projected foreground there
        (:func:`~bayestrack.models.occupancy.point_heights`), inside the height prior's
        range; the prior's mode where nothing is seen: the engines' start of a
        person's shape height.  Unlike :meth:`statures` it takes a top no camera sees
        above as it is: started from the prior above a cut top instead, map's
        estimates moved by chance on realistic crowds (one track of eight seeds drifted
        30 cm), for a shape parameter that reports nothing."""
        obs, xy, top = self._tops(frame, xy, **kwargs)
        hp = self.prior.height
        return hp.clip(np.where(np.isfinite(top), top, hp.mode))

    def _tops(self, frame, xy, **kwargs):
        """The frame, the ground points (n, 2) and the measured top over each (n,)."""
        obs = self.frame(frame)
        xy = np.asarray(xy, dtype=np.float64).reshape(-1, 2)
        return obs, xy, point_heights(self.pack, obs.raw, obs.foreground, xy, **kwargs)

    def statures(self, frame: int | Observation, xy, **kwargs
                 ) -> tuple[np.ndarray, np.ndarray]:
        """Each person's height as the data measure it, and its sd: the top of the
        foreground over each ground point ``xy`` (n, 2) with the
        observation model's ``stature_sd``, or the height prior's mode and sd where
        nothing is seen.  The cameras also say how far above that top the space is seen
        empty (:func:`~bayestrack.models.occupancy.free_above`): within the first
        clearance the top stands; within a higher one ``c`` the crown is somewhere in
        the ``c`` above the top (its middle reported, the sd widened by the interval's,
        ``c / sqrt(12)``); nowhere (the crown outside every image, or hidden) the top
        is a lower bound, and the height is the mean and sd of the prior above it
        (:meth:`HeightPrior.above <bayestrack.models.priors.HeightPrior.above>`).
        What every engine reports as a
        person's height (see :class:`~bayestrack.models.observation.ObservationModel`).

        Parameters
        ----------
        frame : int or Observation
            The frame.
        xy : array_like, shape (n, 2)
            Ground positions, metres.
        **kwargs
            Passed to :func:`~bayestrack.models.occupancy.point_heights`.

        Returns
        -------
        heights, sd : numpy.ndarray, shape (n,)
            Heights and their sd, metres.
        """
        obs, xy, top = self._tops(frame, xy, **kwargs)
        hp = self.prior.height
        seen = np.isfinite(top)
        sd = np.where(seen, self.observation_model.stature_sd or hp.sd, hp.sd)
        height = hp.clip(np.where(seen, top, hp.mode))
        # a crown no camera sees, read as the measured top: on the reference scene
        # of benchmarks/bench_map.py three of ten people, cut by the images' borders,
        # were reported 1.29-0.90 m tall with an sd of 2 cm (20-40 sd off)
        gap = free_above(self.pack, obs.raw, xy, top)
        within = seen & (gap > CLEARANCES[0]) & np.isfinite(gap)
        height[within] = hp.clip(top[within] + 0.5 * gap[within])
        sd[within] = np.hypot(sd[within], gap[within] / np.sqrt(12.0))
        cut = seen & ~np.isfinite(gap)
        if cut.any():
            height[cut], sd[cut] = hp.above(height[cut])
        return height, sd

    # -- densities ----------------------------------------------------------
    @staticmethod
    def _as_positions(X) -> np.ndarray:
        """The (n, 2) positions of ``X`` (positions, or states with heights)."""
        X = np.asarray(X, dtype=np.float64)
        X = X[:, :2] if X.ndim == 2 and X.shape[1] == 3 else X.reshape(-1, 2)
        if not np.all(np.isfinite(X)):
            raise ValueError("positions must be finite")
        return X

    def _as_state(self, X) -> np.ndarray:
        """(n, 3) rows ``x, y, h`` of ``X``; positions alone get the shape's height."""
        A = np.asarray(X, dtype=np.float64)
        if A.ndim == 2 and A.shape[1] == 3:
            if not np.all(np.isfinite(A)):
                raise ValueError("positions and heights must be finite")
            return A
        P = self._as_positions(A)
        return np.column_stack([P, np.full(len(P), self.shape.height)])

    @staticmethod
    def _has_heights(X) -> bool:
        X = np.asarray(X)
        return X.ndim == 2 and X.shape[1] == 3

    def show(self, renderer: SceneRenderer, X) -> float:
        """Render ``X`` (n, 2) positions (people of the shape's height) or (n, 3)
        states on ``renderer`` from scratch, and return its cost (the negative
        log-likelihood relative to the empty scene of the renderer's observation)."""
        return renderer.set_people(self._as_state(X))

    def cost(self, X, frame: int | Observation) -> float:
        """Negative log-likelihood of ``X`` relative to the empty scene."""
        X = self._as_state(X)
        r = self.renderer(frame, capacity=max(len(X), self.prior.max_people))
        return r.set_people(X)

    def log_likelihood(self, X, frame: int | Observation) -> float:
        """log p(frame | X), up to an additive constant that does not depend on X (nor
        on the number of people)."""
        X = self._as_state(X)
        r = self.renderer(frame, capacity=max(len(X), self.prior.max_people))
        return -(r.empty_cost + r.set_people(X))

    def prior_params(self) -> tuple[np.ndarray, np.ndarray]:
        """The parameters of :func:`~bayestrack.models.priors.person_prior_energy` for
        this model (its prior, area and ``2 sigma^2``) and of its height prior: what a
        jitted engine passes to the one prior-energy kernel."""
        key = (self.prior, self.area, self.observation_model.energy_scale)
        if getattr(self, "_prior_key", None) != key:
            self._prior_params = (self.prior.params(self.area, key[2]),
                                  self.prior.height.params())
            self._prior_key = key
        return self._prior_params

    def prior_energy(self, X) -> float:
        """The scene priors' energy in log-probability units (box and distance terms,
        the paper's weights over ``2 sigma^2``; with heights, plus ``-sum log p(h)``)."""
        P = self._as_positions(X)  # checks that the positions are finite
        X = np.ascontiguousarray(X, dtype=np.float64) if self._has_heights(X) else \
            np.ascontiguousarray(P)
        return float(scene_prior_energy(X, *self.prior_params()))

    def log_prior(self, X) -> float:
        """log p(n, X): the count prior, a proper box prior per person (uniform in the
        area, Gaussian tails outside) and the pairwise distance prior.  The density is
        over ordered tuples of positions."""
        n = len(self._as_positions(X))
        scale = self.observation_model.energy_scale
        lp = self.prior.log_count_prior(n)
        if not np.isfinite(lp):
            return -np.inf
        return lp - self.prior_energy(X) - n * self.prior.log_position_normaliser(self.area,
                                                                                   scale)

    def log_posterior(self, X, frame: int | Observation) -> float:
        """Unnormalised log p(n, X | frame)."""
        lp = self.log_prior(X)
        if not np.isfinite(lp):
            return -np.inf
        return lp + self.log_likelihood(X, frame)

    # -- least squares ------------------------------------------------------
    def _pixel_residuals(self, synth: np.ndarray, obs: Observation) -> np.ndarray:
        valid = obs.weight > 0
        r = (obs.obs[valid] - synth[valid]) * np.sqrt(obs.weight[valid])
        if self.observation_model.loss == "gaussian":
            return r
        # sqrt(2 rho) with rho shifted to be 0 at r = 0, so 0.5 r^2 is the cost.
        kappa = self.observation_model.kappa()
        rho = -np.log(np.exp(-0.5 * r * r) + kappa) + np.log1p(kappa)
        return np.sign(r) * np.sqrt(2.0 * np.maximum(rho, 0.0))

    def prior_residuals(self, X) -> np.ndarray:
        """Residuals whose half squared norm is :meth:`prior_energy` (up to a constant
        per person for the height prior, see :meth:`HeightPrior.residuals`)."""
        P = self._as_positions(X)
        scale = self.observation_model.energy_scale
        rb, _ = box_residuals(P, self.area)
        rd = distance_residuals(P, self.prior.delta)[0]
        parts = [np.sqrt(2 * self.prior.alpha / scale) * rb,
                 np.sqrt(2 * self.prior.beta / scale) * rd]
        if self._has_heights(X):
            parts.append(self.prior.height.residuals(np.asarray(X, dtype=np.float64)[:, 2])[0])
        return np.concatenate(parts)

    def residuals(self, X, frame: int | Observation) -> np.ndarray:
        """Residual vector over every measured pixel of every camera, then the prior
        terms: ``0.5 |r|^2 = -log_posterior`` up to a constant at fixed n."""
        S = self._as_state(X)
        obs = self.frame(frame)
        r = self.renderer(obs, capacity=max(len(S), self.prior.max_people))
        r.set_people(S)
        return np.concatenate([self._pixel_residuals(r.depth, obs), self.prior_residuals(X)])

    def synthetic(self, X, frame: int | Observation | None = None) -> list[np.ndarray]:
        """Per-camera synthetic depth of ``X`` over the empty scene."""
        X = self._as_state(X)
        r = self.renderer(frame if frame is not None else self._blank(),
                          capacity=max(len(X), self.prior.max_people))
        r.set_people(X)
        return [img.copy() for img in r.images()]

    def _blank(self) -> Observation:
        P = self.pack.n_pixels
        zeros = np.zeros(P)
        return Observation(self.empty, self.empty, zeros, zeros.astype(bool), zeros,
                           np.ones(len(self.pack), dtype=bool))

    # -- derivatives (issue 3) ----------------------------------------------
    def jacobian(self, X, frame: int | Observation):
        """``dr/dX`` of :meth:`residuals` as a ``scipy.sparse`` CSR matrix (rows: measured
        pixels, then prior terms; columns ``x_0, y_0, x_1, ...``).  Pixel rows use the
        OpenDR-style derivative of :mod:`bayestrack.render.gradient` (the z-buffer
        itself is piecewise constant at silhouettes); prior rows are exact."""
        from bayestrack.models.jacobian import scene_jacobian

        return scene_jacobian(self, X, frame)

    def normal_equations(self, X, frame: int | Observation):
        """``(J^T J, J^T r, cost)`` at ``X``: the Gauss-Newton normal equations of
        :meth:`residuals` accumulated without forming ``J``, and ``0.5 |r|^2`` relative
        to the empty scene (``cost(X) + prior_energy(X)``)."""
        from bayestrack.models.jacobian import normal_equations

        X = X if self._has_heights(X) else self._as_positions(X)
        r = self.renderer(frame, capacity=max(len(X), self.prior.max_people))
        return normal_equations(self, r, X)
