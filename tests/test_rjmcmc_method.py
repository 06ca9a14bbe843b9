"""The rjmcmc / ensemble methods through the registry, seeding, observers,
diagnostics and the ArviZ export."""
from __future__ import annotations

import numpy as np
import pytest

from bayestrack.inference import diagnostics
from bayestrack.inference.base import Linker
from bayestrack.inference.rjmcmc import (COUNTING_PRIOR, RJMCMC, Observer, RJMCMCConfig,
                                         scene_model)
from bayestrack.inference.moves import GaussianStep, RandomWalk
from bayestrack.io import load_recording
from bayestrack.methods import get_method
from bayestrack.models import ObservationModel, PersonShape, SceneModel
from bayestrack.render import render_depth
from bayestrack.sim import SimulationConfig, simulate


TINY = RJMCMCConfig(n_chains=2, burn_in=600, warm_burn_in=200, n_draws=30, thin=5,
                    walk_sd=0.03)


@pytest.fixture(scope="module")
def recording(tmp_path_factory):
    out = tmp_path_factory.mktemp("rec") / "two"
    simulate(out, SimulationConfig(people=2, frames=3, cameras=3, size=(188, 120), rgb=False),
             rng=5)
    return load_recording(out)


def test_same_seed_same_chains(recording):
    model = scene_model(recording)
    runs = [RJMCMC(model, TINY, rng=seed).run_frame(recording.frames[0]) for seed in (3, 3, 4)]
    assert np.array_equal(runs[0].traces["n"], runs[1].traces["n"])
    assert np.array_equal(runs[0].traces["log_posterior"], runs[1].traces["log_posterior"])
    assert np.array_equal(runs[0].map_positions, runs[1].map_positions)
    assert not np.array_equal(runs[0].traces["log_posterior"], runs[2].traces["log_posterior"])


def test_count_and_track_methods(recording):
    frames = recording.frames
    counted = list(get_method("rjmcmc").count(recording, frames, rng=1, engine=TINY))
    assert [f for f, _ in counted] == frames
    for _, rows in counted:
        assert rows[0]["n"] == 2 and rows[0]["p"][2] >= 0.5 and rows[0]["p"].sum() == pytest.approx(1)
    tracked = list(get_method("rjmcmc").track(recording, frames, rng=1, engine=TINY))
    gt = recording.ground_truth()
    for f, rows in tracked:
        assert len(rows) == 2 and {r["id"] for r in rows} == {0, 1}
        truth = gt[gt.frame == f][["x", "y"]].to_numpy()
        est = np.array([[r["x"], r["y"]] for r in rows])
        d = np.hypot(*(truth[:, None] - est[None]).transpose(2, 0, 1)).min(axis=1)
        assert d.max() < 0.2
        assert all(r["sxx"] >= 0 and r["syy"] >= 0 for r in rows)
    fixed = list(get_method("rjmcmc").track(recording, frames[:1], people=2, rng=1,
                                            engine=TINY))
    assert len(fixed[0][1]) == 2


def test_ensemble_method(recording):
    from bayestrack.inference.ensemble import EnsembleConfig

    rows = list(get_method("ensemble").track(recording, recording.frames[:2], people=2, rng=0,
                                             sampler=EnsembleConfig(burn_in=30, n_steps=30)))
    assert [len(r) for _, r in rows] == [2, 2]
    assert {r["id"] for r in rows[1][1]} == {0, 1}


class Recorder(Observer):
    def __init__(self):
        self.draws, self.frames = 0, []

    def on_draw(self, frame, chain, draw, n, log_posterior, positions):
        self.draws += 1
        assert len(positions) == n

    def on_frame(self, result):
        self.frames.append(result.frame)


def test_observers_and_diagnostics(recording):
    rec = Recorder()
    sampler = RJMCMC(scene_model(recording), TINY, rng=2, observers=[rec])
    results = list(sampler.run(recording.frames[:2]))
    assert rec.frames == recording.frames[:2]
    assert rec.draws == 2 * TINY.n_chains * TINY.n_draws
    r = results[1]
    assert set(r.rhat) == {"n", "n_inside", "n_seen", "log_posterior", "x_mean", "y_mean"}
    assert r.rhat["n"] == 1.0  # both chains hold two people throughout
    assert r.ess["n"] == TINY.n_chains * TINY.n_draws
    assert 0 < r.acceptance["walk"] < 1


def test_diagnostics_against_known_cases():
    rng = np.random.default_rng(0)
    iid = rng.standard_normal((4, 2000))
    assert diagnostics.rhat(iid) < 1.01
    assert 6000 < diagnostics.ess_bulk(iid) < 10000
    ar = np.zeros((4, 4000))
    for t in range(1, 4000):
        ar[:, t] = 0.9 * ar[:, t - 1] + rng.standard_normal(4)
    # AR(1): ESS = N (1 - phi) / (1 + phi)
    assert diagnostics.ess(ar) == pytest.approx(16000 * 0.1 / 1.9, rel=0.3)
    shifted = iid + np.array([0, 0, 0, 1.0])[:, None]
    assert diagnostics.rhat(shifted) > 1.1


def test_linker_keeps_identities():
    link = Linker(gate=0.5, max_gap=1)
    assert link(np.array([[0, 0], [2, 0]])).tolist() == [0, 1]
    assert link(np.array([[2.1, 0], [0.1, 0]])).tolist() == [1, 0]
    assert link(np.array([[5, 5]])).tolist() == [2]
    assert link(np.array([[2.2, 0]])).tolist() == [1]   # missed one frame: kept
    assert link(np.zeros((0, 2))).tolist() == []
    assert link(np.array([[0.2, 0]])).tolist() == [3]   # missed two: a new track


def test_inference_data_export(recording):
    pytest.importorskip("arviz")
    r = RJMCMC(scene_model(recording), TINY, rng=0).run_frame(recording.frames[0])
    idata = r.to_inference_data()
    assert idata.posterior["n"].shape == (TINY.n_chains, TINY.n_draws)
    for name, trace in r.traces.items():
        assert np.array_equal(idata.posterior[name].to_numpy(), trace)


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_diagnostics_agree_with_arviz(seed):
    """Our rank-normalised split R-hat and bulk ESS against ArviZ's on AR(1) chains
    (correlated, one chain shifted so that R-hat is well above 1).  R-hat is the same
    formula; the ESS truncates Geyer's sequence a lag apart from ArviZ's (about 0.3 %
    here), hence the looser tolerance."""
    az = pytest.importorskip("arviz")
    rng = np.random.default_rng(seed)
    x = np.zeros((4, 500))
    for t in range(1, 500):
        x[:, t] = 0.9 * x[:, t - 1] + rng.normal(size=4)
    for chains in (x, x + np.array([[0.0], [0.0], [0.0], [1.5]])):
        assert diagnostics.rhat(chains) == pytest.approx(float(az.rhat(chains)), rel=1e-6)
        assert diagnostics.ess_bulk(chains) == pytest.approx(
            float(az.ess(chains, method="bulk")), rel=0.01)


def test_early_rejection_leaves_the_chains_unchanged(recording, monkeypatch):
    """Cutting proposals short is exact: the same seed gives the same chains with and
    without it (and it does cut)."""
    from bayestrack.render.pack import SceneRenderer

    model = scene_model(recording)
    cut = []
    priced = SceneRenderer.propose

    def counting(self, slots, new_xy, new_active=None, limit=np.inf, new_heights=None):
        d = priced(self, slots, new_xy, new_active, limit, new_heights)
        cut.append(d == np.inf)
        return d

    monkeypatch.setattr(SceneRenderer, "propose", counting)
    fast = RJMCMC(model, TINY, rng=8).run_frame(recording.frames[0])
    assert np.mean(cut) > 0.2, np.mean(cut)
    monkeypatch.setattr(SceneRenderer, "propose",
                        lambda self, slots, new_xy, new_active=None, limit=np.inf,
                        new_heights=None: priced(self, slots, new_xy, new_active,
                                                 new_heights=new_heights))
    slow = RJMCMC(model, TINY, rng=8).run_frame(recording.frames[0])
    assert np.array_equal(fast.traces["n"], slow.traces["n"])
    assert np.allclose(fast.traces["log_posterior"], slow.traces["log_posterior"], rtol=0,
                       atol=1e-6)
    assert np.array_equal(fast.map_positions, slow.map_positions)


def test_people_hidden_from_every_camera_are_not_counted():
    """A person straight behind another along the only camera's line of sight is in
    the state but not in view: the count is of the people the cameras see."""
    from bayestrack.geometry import Area, Rig

    from conftest import make_camera

    cam = make_camera("front", [0.0, 0.0, 1.3], [0.0, 5.0, 1.0], 80, 60)
    model = SceneModel(Rig((cam,), Area(-2.0, 2.0, 1.0, 6.0), 10.0),
                       observation=ObservationModel(loss="robust"), prior=COUNTING_PRIOR)
    front, behind, aside = [0.0, 2.0], [0.0, 4.0], [1.0, 3.5]
    depth = render_depth(model.rig, PersonShape(), np.array([front, aside]))[0]
    ground = cam.ground_depth()
    obs = model.observe([np.where(depth > 0, np.minimum(depth, ground), ground)])
    sampler = RJMCMC(model, RJMCMCConfig(n_chains=1, burn_in=0, n_draws=4, thin=1),
                     rng=0, moves=[(RandomWalk(GaussianStep(1e-6)), 1.0)])
    res = sampler.run_frame(obs, init=[np.array([front, behind, aside])])
    assert np.all(res.traces["n_inside"] == 3)
    assert res.mode == 2 and res.count_probs[2] == 1.0
    assert sampler.in_view(obs, np.array([front, behind, aside])).tolist() == \
        [True, False, True]
    # the hidden person costs prior and explains nothing: the MAP is without them
    np.testing.assert_allclose(res.map_positions[:, :2], [front, aside], atol=1e-4)
    assert res.map_seen.tolist() == [True, True]


def test_people_mostly_out_of_the_image_are_not_counted():
    """One camera looking down on an area wider than its view (as the real top-view
    recording's): a person counts when at least ``min_in_image_fraction`` of their
    silhouette (the default, 0.65, and half) falls inside the image, measured
    here independently on a camera with a wider image (same focal length and centre
    of projection, full resolution)."""
    from dataclasses import replace

    from bayestrack.geometry import Area, Rig

    from conftest import make_camera

    cam = make_camera("top", [0.0, 0.0, 2.75], [0.0, 0.3, 0.0], 96, 60)
    model = SceneModel(Rig((cam,), Area(-4.0, 4.0, -3.0, 3.0), 10.0),
                       observation=ObservationModel(loss="robust"), prior=COUNTING_PRIOR)
    K = cam.K.copy()
    K[0, 2] += 2 * cam.width
    K[1, 2] += 2 * cam.height
    wide = replace(cam, width=5 * cam.width, height=5 * cam.height, K=K)
    shape = PersonShape().for_heights(np.array([1.7]))
    xs = np.linspace(0.0, 2.6, 27)
    shares = []
    for x in xs:
        ids = render_depth([wide], shape, np.array([[x, 0.3]]), return_ids=True)[1][0]
        body = ids >= 0
        inside = body[2 * cam.height:3 * cam.height, 2 * cam.width:3 * cam.width].sum()
        shares.append(inside / body.sum())
    shares = np.array(shares)
    assert shares[0] == 1.0 and shares[-1] < 0.1  # the sweep crosses the border
    ground = cam.ground_depth()
    obs = model.observe([ground])
    people = np.column_stack([xs, np.full_like(xs, 0.3), np.full_like(xs, 1.7)])
    def counted(config):
        sampler = RJMCMC(model, config, rng=0)
        return np.array([sampler.in_view(obs, person[None])[0] for person in people])

    for least in (RJMCMCConfig().min_in_image_fraction, 0.5):
        clear = np.abs(shares - least) > 0.05  # the quarter-resolution count's tolerance
        assert clear.sum() >= 20
        seen = counted(RJMCMCConfig(min_in_image_fraction=least))
        assert seen[clear].tolist() == (shares >= least)[clear].tolist(), \
            (least, shares.round(2), seen)
    # negative control: without the rule, people mostly out of the image count
    assert counted(RJMCMCConfig(min_in_image_fraction=0.0))[shares < 0.45].sum() >= 3


def test_a_person_framed_by_one_camera_and_shown_by_another_counts():
    """A person in the middle of a side camera's image but hidden there behind a taller
    one, and shown unhidden by a top camera whose border cuts them (less than half of
    their silhouette inside), is in view: one image frames them, another shows them.
    The same person with the top camera moved on, so that no camera shows them, is not
    (the negative control)."""
    from bayestrack.geometry import Area, Rig

    from conftest import make_camera

    side = make_camera("side", [0.0, 2.0, 1.2], [3.0, 2.0, 0.9], 96, 72)
    X = np.array([[3.0, 2.0, 1.6], [2.2, 2.0, 1.9]])  # the person, and who hides them

    def sampler_and_views(top_x):
        top = make_camera("top", [top_x, 2.0, 3.0], [top_x, 2.0, 0.0], 96, 72)
        model = SceneModel(Rig((side, top), Area(0.0, 6.0, 0.0, 4.0), 10.0),
                           observation=ObservationModel(loss="robust"), prior=COUNTING_PRIOR)
        obs = model.observe([cam.ground_depth() for cam in model.rig.cameras])
        sampler = RJMCMC(model, RJMCMCConfig(), rng=0)
        r = model.renderer(model.frame(obs), capacity=4)
        model.show(r, X)
        slot = int(np.flatnonzero(r.active)[0])
        return sampler, obs, r.owned_pixels()[:, slot], r.silhouette_pixels(slot), \
            sampler._in_image(r, slot)

    sampler, obs, own, alone, in_image = sampler_and_views(4.6)
    # the scene is as described: hidden where framed, cut where shown
    assert own[0] < 0.2 * alone[0] and in_image[0] == 1.0
    assert own[1] >= 0.2 * alone[1] > 0 and 0.2 < in_image[1] < 0.5
    assert sampler.in_view(obs, X).tolist() == [True, True]
    sampler, obs, own, alone, in_image = sampler_and_views(5.5)
    assert own[1] < 0.2 * max(alone[1], 1)
    assert sampler.in_view(obs, X).tolist() == [False, True]


def test_in_image_shares_count_what_the_renderer_draws():
    """The in-image share, counted by ray tests over the person's box, is the share of
    the pixels ``render_depth`` draws for that person alone on the same unbounded
    views, for people across every border of a three-camera rig, tall and short."""
    from bayestrack.inference.rjmcmc import _InImageShares, _unbounded_views
    from bayestrack.models.shape import shapes_for_heights

    from conftest import overhead_rig

    cams = overhead_rig().cameras
    views, shares = _unbounded_views(cams), _InImageShares(cams)
    rng = np.random.default_rng(11)
    partial = 0
    for _ in range(40):
        xy, h = rng.uniform([-2.0, -2.0], [8.0, 6.0]), rng.uniform(1.0, 2.0)
        shape = shapes_for_heights(PersonShape(), np.array([h]))
        ids = render_depth(views, shape, xy[None], return_ids=True)[1]
        drawn = []
        for image in ids:
            body = image >= 0
            rows, cols = body.shape[0] // 3, body.shape[1] // 3
            inside = body[rows:2 * rows, cols:2 * cols].sum()
            drawn.append(inside / body.sum() if body.any() else 0.0)
        drawn = np.array(drawn)
        partial += int(np.sum((drawn > 0) & (drawn < 1)))
        np.testing.assert_array_equal(shares(xy, shape[0]), drawn)
    assert partial >= 10  # the people do straddle borders


@pytest.mark.parametrize("bad", [{"n_chains": 0}, {"burn_in": -1}, {"walk": -0.1},
                                 {"prior_proposal": 0.5, "peak_proposal": 0.5},
                                 {"peak_sd": 0.0}, {"min_seen_pixels": -1},
                                 {"min_seen_fraction": 1.5}])
def test_bad_configurations_are_refused(bad):
    with pytest.raises(ValueError):
        RJMCMCConfig(**bad)
