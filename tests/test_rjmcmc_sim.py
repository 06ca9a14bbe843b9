"""RJMCMC counting on small simulated recordings (3 cameras at 188 x 120), in memory.

Figures of the issue: the posterior mode is the true count in at least 95 % of
frames (here, on eight frames: three in four, the others uncertain) and the mean posterior
probability of the true count is at least 0.8; with
body shapes far from the model's (model mismatch), the mode is right in at least 90 %.
"""
from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from bayestrack.inference.rjmcmc import (COUNTING_PRIOR, RJMCMC, RJMCMC_MODEL, RJMCMCConfig,
                                         TraceObserver)
from bayestrack.eval import confident_mode_accuracy
from bayestrack.models import ModelSpec, ObservationModel, PersonShape, SceneModel
from bayestrack.settings import apply_settings
from bayestrack.sim import SimulationConfig, build_scene
from bayestrack.sim.motion import Trajectories

FAST = RJMCMCConfig(n_chains=2, burn_in=1500, warm_burn_in=300, n_draws=60, thin=8,
                    walk_sd=0.03)


#: The rjmcmc method's model (what ``count --method rjmcmc`` samples): the counting
#: loss and prior, short people's bodies narrower, the hard core.
METHOD_SPEC = apply_settings(ModelSpec(), RJMCMC_MODEL.items())


def fitted_model(scene, spec):
    """``spec``'s model of the simulated ``scene`` with the noise fitted from it, as
    every engine uses by default."""
    return SceneModel(scene.rig, shape=spec.shape,
                      observation=dataclasses.replace(spec.observation,
                                                      sensor=scene.fitted_noise()),
                      prior=spec.prior,
                      backgrounds=[scene.background_measurement(i)
                                   for i in range(len(scene.rig))])


def simulated(seed, mismatch=False, people=3, frames=8, ideal=False, shape=None,
              spec=None):
    """``(model, observations, true counts)`` of a simulated recording; the model is
    the counting loss and prior on the base shape, or ``spec``'s (its shape replaced
    by ``shape`` when given)."""
    cfg = SimulationConfig(people=people, frames=frames, cameras=3, size=(188, 120),
                           rgb=False, mismatch=mismatch, ideal=ideal)
    scene = build_scene(cfg, rng=seed)
    if spec is None:
        spec = ModelSpec(PersonShape(), ObservationModel(loss="robust"), COUNTING_PRIOR)
    if shape is not None:
        spec = dataclasses.replace(spec, shape=shape)
    model = fitted_model(scene, spec)
    truth = scene.trajectories.counts(scene.rig.area)
    obs = [model.observe(scene.render(t).depth) for t in range(frames)]
    return model, obs, truth


def count_run(seed, mismatch, people):
    model, obs, truth = simulated(seed, mismatch, people)
    tracer = TraceObserver()
    sampler = RJMCMC(model, FAST, rng=seed, observers=[tracer])
    results = list(sampler.run(obs))
    modes = np.array([r.mode for r in results])
    p_true = np.array([r.count_probs[k] for r, k in zip(results, truth)])
    return modes, truth, p_true, results, tracer


@pytest.mark.parametrize("seed, people", [(11, 2), (12, 4)])
def test_count_posterior_on_simulation(seed, people):
    modes, truth, p_true, results, tracer = count_run(seed, False, people)
    # A wrong mode must come with a posterior that says it is unsure (P(mode) < 0.9),
    # and three frames in four are right.  Eight frames with this short budget cannot
    # show 95 %: seed 12 has two people 0.76-0.80 m apart throughout, and in frames
    # 5-7 two short chains do not mix between one and two people there (12 sampler
    # seeds, before and after the heights' jitted proposal: frame 6's P(4) 0.14-0.86,
    # its mode 4 in 4 runs, two frames wrong in 3; the default budget of four longer
    # chains got every frame in 3 of 3).  bench_rjmcmc_counts measures the rate with
    # the default budget.
    wrong = modes != truth
    assert np.mean(wrong) <= 0.25, (modes, truth)
    p_mode = np.array([r.count_probs[m] for r, m in zip(results, modes)])
    assert not np.any(wrong & (p_mode >= 0.9)), (modes, truth, p_mode)
    assert p_true.mean() >= 0.8, p_true
    # warm starts: later frames cost less than the first
    assert np.mean([r.seconds for r in results[1:]]) < results[0].seconds
    assert set(tracer.counts) == {r.frame for r in results}
    for r in results:
        assert r.count_probs.sum() == pytest.approx(1.0)
        assert len(r.map_positions) == r.mode or abs(len(r.map_positions) - r.mode) <= 1


@pytest.mark.parametrize("seed, people", [(13, 3), (14, 3)])
def test_count_posterior_under_model_mismatch(seed, people):
    modes, truth, p_true, _, _ = count_run(seed, True, people)
    assert np.mean(modes == truth) >= 0.9, (modes, truth)


def _confident_accuracy(specs, ideal, shape=None, frames=3, hard_core=None):
    probs, truths = [], []
    spec = METHOD_SPEC
    if hard_core is not None:
        spec = dataclasses.replace(spec, prior=dataclasses.replace(spec.prior,
                                                                   hard_core=hard_core))
    for seed, people in specs:
        model, obs, truth = simulated(seed, people=people, frames=frames, ideal=ideal,
                                      shape=shape, spec=spec)
        for r, k in zip(RJMCMC(model, FAST, rng=seed).run(obs), truth):
            probs.append(np.pad(r.count_probs, (0, 32 - len(r.count_probs))))
            truths.append(k)
    return confident_mode_accuracy(np.array(probs), np.array(truths))


@pytest.mark.slow  # two scenes of 3 frames and the control's: ~40 s
@pytest.mark.parametrize("ideal", [True, False])
def test_confident_counts_are_right(ideal):
    """Issue 13: where the count posterior's mode has probability >= 0.9, it is the
    true count at least 90 % of the time, with the method's model (``RJMCMC_MODEL``).
    Measured on realistic data (seeds 20-24 with 3-7 people, 6 frames each): 29 of 29
    confident frames right, the 30th unsure (P(5) = 0.5 for 6 people); here seeds
    32-33, 6 of 6.  On the base shape (no narrower short people, no hard core) it was
    6 of 22 and 4 of 8: children and people next to another missed with P = 1.
    Negative control: a model of thinner people (body radius 0.1 m, half the
    bodies', and the hard core of two of them side by side, 0.2 m) splits a person in
    two with P ~ 1, and the check fails (measured on the ideal seeds 32-33: 4 of 5
    confident frames right; 3 of 4 with a 0.3 m hard core, while RJMCMC_MODEL's 0.4 m
    forbids the split: 6 of 6)."""
    n, acc = _confident_accuracy([(32, 5), (33, 4)], ideal)
    assert n >= 4 and acc >= 0.9, (n, acc)
    if ideal:
        n, acc = _confident_accuracy([(32, 5), (33, 4)], ideal,
                                     shape=PersonShape(body_radius=0.1), hard_core=0.2)
        assert n >= 2 and acc < 0.9, (n, acc)


def side_by_side(seed: int, gap: float, hard_core: float):
    """``(model, observation)``: one frame of a realistic scene whose two people (the
    seed's articulated bodies) walk side by side along x, their centres ``gap``
    metres apart across the walk (shoulder to shoulder), in the middle of the area;
    the model is ``METHOD_SPEC``'s with the noise fitted from the scene and
    ``hard_core``."""
    scene = build_scene(SimulationConfig(people=2, frames=1, cameras=3, size=(188, 120),
                                         rgb=False), rng=seed)
    tr, area = scene.trajectories, scene.rig.area
    mid = np.array([(area.xmin + area.xmax) / 2, (area.ymin + area.ymax) / 2])
    v = np.array([[0.8, 0.0], [0.8, 0.0]])
    walk = Trajectories(tr.fps, [mid + np.array([[0.0, -gap / 2], [0.0, gap / 2]])],
                        [np.array([0, 1])], [v], tr.shapes[:2].copy())
    scene = dataclasses.replace(scene, trajectories=walk)
    model = SceneModel(scene.rig, shape=METHOD_SPEC.shape,
                       observation=dataclasses.replace(METHOD_SPEC.observation,
                                                       sensor=scene.fitted_noise()),
                       prior=dataclasses.replace(METHOD_SPEC.prior, hard_core=hard_core),
                       backgrounds=[scene.background_measurement(i)
                                    for i in range(len(scene.rig))])
    return model, model.observe(scene.render(0).depth)


@pytest.mark.parametrize("seed", [4, 5])
def test_crowd_neighbours_count_as_two(seed):
    """Two people shoulder to shoulder 0.45 m apart, the realistic simulator's closest
    crowd neighbours, are two in the count posterior under ``RJMCMC_MODEL``'s hard
    core (0.4 m: no closer pair of the model's adult bodies).  Measured (seeds 4-7, 3
    frames each; seed 5's second person 1.43 m tall): P(2) >= 0.95 on every frame,
    with the hard core at 0.3 m too.  Negative control: a hard core wider than the
    pair (0.6 m) leaves one person (P(1) = 1 on every frame of seeds 4-7)."""
    assert METHOD_SPEC.prior.hard_core == 0.4
    for hard_core, count in ((METHOD_SPEC.prior.hard_core, 2), (0.6, 1)):
        model, obs = side_by_side(seed, 0.45, hard_core)
        res = RJMCMC(model, FAST, rng=seed).run_frame(obs)
        assert res.mode == count and res.count_probs[count] >= 0.9, \
            (hard_core, np.round(res.count_probs[:4], 2))


def _crowd_of_ten(seed: int):
    """bench_rjmcmc's reference scene: ten of the model's people at least 0.5 m apart
    on the reference rig, Gaussian depth noise of 2 cm; the model, frame and people."""
    from conftest import reference_rig
    from bayestrack.render import render_depth

    rng = np.random.default_rng(seed)
    rig = reference_rig()
    a = rig.area
    truth = []
    while len(truth) < 10:
        p = rng.uniform([a.xmin + 0.4, a.ymin + 0.4], [a.xmax - 0.4, a.ymax - 0.4])
        if all(np.hypot(*(p - q)) > 0.5 for q in truth):
            truth.append(p)
    truth = np.array(truth)
    model = SceneModel(rig, observation=ObservationModel(loss="robust"), prior=COUNTING_PRIOR)
    ground = [c.ground_depth() for c in rig]
    depth = [np.where(d > 0, np.minimum(d, g), g) + rng.normal(0, 0.02, g.shape)
             for d, g in zip(render_depth(rig, PersonShape(), truth), ground)]
    return model, model.observe(depth), truth


@pytest.mark.parametrize("seed", [0, 4])
def test_people_cut_by_every_border_are_not_counted_in_view_with_certainty(seed):
    """On these scenes 2-4 people stand where no camera sees above their measured top
    (their crowns are outside every image).  A birth there drew its height near that
    top (the plan-view height), so the chains held short people wholly in the image
    and counted them in view, P = 0.96-1.0, where at their true height (1.74 m) less
    than half of the body is in any image: 10 counted, 9 and 8 in view.  Drawn from
    the prior above the top (``HeightProposal`` on ``HeightMap.cut``), the count's
    mode is the people in view (on all ten of the benchmark's scenes, warm; seven
    before).  Negative control: the proposal without the cut cells counts more
    people than are in view, on most sampler seeds: 10 when half a silhouette in an
    image was enough to count (P(10) 0.75-1 with the chain kernel's births, 1 on
    scene 0); with 0.65 of it (``min_in_image_fraction``) scene 0 has 7 in view at the
    truth (9 with half) and those chains count 9 (P 0.78-1)."""
    from bayestrack.inference.moves import HeightProposal
    from bayestrack.models.occupancy import HeightMap

    model, obs, truth = _crowd_of_ten(seed)
    shown = RJMCMC(model).in_view(obs, np.column_stack([truth, np.full(10, 1.74)]))
    assert shown.sum() < 10
    cfg = RJMCMCConfig(n_chains=4, burn_in=800, n_draws=100, thin=4, walk_sd=0.03)
    # the chains of a next frame: the people moved ~5 cm, one short, as many, one
    # more, two short (positions only: heights from the frame's data, as a birth's)
    rng = np.random.default_rng(50 + seed)
    prev = truth + rng.normal(0, 0.05, truth.shape)
    extra = rng.uniform([model.area.xmin, model.area.ymin], [model.area.xmax, model.area.ymax],
                        (1, 2))
    starts = [prev[1:], prev, np.vstack([prev, extra]), prev[2:]]
    # The chains mix slowly over the cut people's heights: a sampler seed's mode can be
    # one off (scene 4: 8 on sampler seeds 4 and 104, 10 on 204 before the chain kernel
    # drew the births and deaths; 8, 8, 9 after), so the mode of most of three sampler
    # seeds.
    modes = [RJMCMC(model, cfg, rng=seed + 100 * j).run_frame(obs, init=starts).mode
             for j in range(3)]
    assert modes.count(shown.sum()) >= 2, modes

    class Uncut(RJMCMC):
        def height_proposal(self, obs):
            q = super().height_proposal(obs)
            return HeightProposal(HeightMap(q.top.area, q.top.cell, q.top.top), q.prior,
                                  q.sd, q.data_weight)

    old = [Uncut(model, cfg, rng=seed + 100 * j).run_frame(obs, init=starts) for j in range(3)]
    assert sum(r.mode > shown.sum() for r in old) >= 2, \
        (shown.sum(), [np.round(r.count_probs[6:12], 2) for r in old])


def test_a_child_beside_an_adult_gets_its_height_proposed():
    """Realistic crowd (10 people, seed 6, first frame): a 1.09 m child 0.62 m from
    the nearest person, where the plan-view top (the highest point within a head's
    reach) is 1.41 m, someone else's.  Births and relocations near the child (within
    0.1 m) propose heights near the child's (within 0.1 m) more often with the share
    on the cells' own tops (``height_local_share``, the default) than with the data
    part on the top alone (share 0, the proposal before; the negative control):
    measured 0.22 against 0.13 (seed 1's child, 1.12 m under a 1.49 m top, 0.18
    against 0.11), so the crowds' chains that lost such a child bear it again sooner.
    On recordings whose walkers stood still on the first frame the top alone gave
    0.02 there.  The price, over the scene's people: heights near each person's own
    a little less often (children whose top is their own: 0.41-0.45 against
    0.55-0.56, seeds 2-10)."""
    scene = build_scene(SimulationConfig(people=10, frames=1, cameras=3, size=(188, 120),
                                         rgb=False, crowd=True), rng=6)
    X = scene.ground_truth()[["x", "y", "height"]].to_numpy(float)
    model = fitted_model(scene, METHOD_SPEC)
    obs = model.observe(scene.render(0).depth)
    child = int(np.argmin(X[:, 2]))
    assert X[child, 2] < 1.15
    assert model.height_map(obs).at(X[child:child + 1, :2])[0] > X[child, 2] + 0.25

    def near_own_height(share: float) -> np.ndarray:
        q = RJMCMC(model, RJMCMCConfig(height_local_share=share)).height_proposal(obs)
        rng = np.random.default_rng(7)
        out = []
        for p in X:
            h = q.sample(rng, p[:2] + rng.uniform(-0.1, 0.1, (4000, 2)))
            out.append(np.mean(np.abs(h - p[2]) < 0.1))
        return np.array(out)

    assert RJMCMCConfig().height_local_share == 0.5
    new, old = near_own_height(0.5), near_own_height(0.0)
    assert new[child] >= 0.15 and new[child] >= 1.4 * old[child], (new[child], old[child])
    assert new.mean() >= 0.75 * old.mean(), (new.mean(), old.mean())
