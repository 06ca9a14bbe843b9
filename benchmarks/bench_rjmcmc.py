"""RJMCMC throughput and time to a converged count on the reference scene (issue 4).

Throughput: proposals per second for 10 people seen by 3 cameras at 376 x 240 on one
core (robust loss, the counting default), with the ratio against the same sampler
pricing every proposal by re-rendering whole images (``SceneRenderer.set_people``),
measured in the same run.  Two regimes, because early rejection (``kernels.propose``)
cuts most proposals short near the mode but fewer while the chain is still moving:
chains started at the true configuration, and chains started as the convergence test
starts them (below), timed over their burn-in.

Convergence: each of several scenes is the "next frame" of a sequence: every chain
starts from the previous frame's people moved by ~5 cm, and with a different count
(one person short, as many, one spurious person more, two short), so that agreement
means the trans-dimensional moves repaired the count rather than that the chains
began where they ended.  A frame counts as converged when the split R-hat of the
count (people in the area the cameras see) is below 1.05 *and* every chain ends in the same configuration
(same number of people, matched within 5 cm).  The posterior of positions is far
sharper than a centimetre under the independent-pixel likelihood, so the R-hat of
positions or of the log-posterior says nothing here (the chains barely move once at
the mode); the agreement of the chains' final states is the position check that
does.  Reported for fixed budgets (the setting a user picks): seconds per frame and
the fraction of scenes converged; and cold starts (occupancy peaks, one fewer / as
many / one more, the sampler's default).

    NUMBA_NUM_THREADS=1 python benchmarks/bench_rjmcmc.py
"""
from __future__ import annotations

import time

import numpy as np
from scipy.optimize import linear_sum_assignment

from bayestrack.inference.moves import ChainState, Move, MoveContext
from bayestrack.inference.rjmcmc import COUNTING_PRIOR, RJMCMC, RJMCMCConfig
from bayestrack.models import ObservationModel, PersonShape, SceneModel
from bayestrack.render import render_depth

from common import crowd, reference_rig

N_PEOPLE = 10


class FullRender(Move):
    """A move priced by re-rendering every image: the baseline."""

    def __init__(self, inner: Move):
        self.inner, self.kinds = inner, inner.kinds

    def get_proposal(self, ctx):
        return self.inner.get_proposal(ctx)

    def propose(self, ctx: MoveContext, state: ChainState):
        p = self.get_proposal(ctx)
        if not p.log_ratio > -np.inf:
            return p.kind, False
        r = ctx.renderer
        act = r.active.copy()
        act[p.slots] = p.new_active
        if ctx.heights is None:
            pos = r.positions.copy()
            pos[p.slots] = p.new_xy
        else:  # states x, y, h (issue 19)
            pos = np.column_stack([r.positions, r.heights])
            pos[p.slots, :2] = p.new_xy
            if p.new_h is not None:
                pos[p.slots, 2] = p.new_h
        X = pos[act]
        lp = ctx.log_prior(X)
        if not lp > -np.inf:
            return p.kind, False
        old_cost, old = r.cost, (r.people if ctx.heights is None else r.state)
        new_cost = r.set_people(X)
        if np.log(ctx.rng.random()) < lp - state.log_prior - (new_cost - old_cost) + p.log_ratio:
            state.log_prior = lp
            return p.kind, True
        r.set_people(old)
        return p.kind, False


def scene(seed=0, n=N_PEOPLE):
    rng = np.random.default_rng(seed)
    rig = reference_rig()
    truth = crowd(rng, n, rig.area)
    model = SceneModel(rig, observation=ObservationModel(loss="robust"), prior=COUNTING_PRIOR)
    ground = [c.ground_depth() for c in rig]
    depth = [np.where(d > 0, np.minimum(d, g), g) + rng.normal(0, 0.02, g.shape)
             for d, g in zip(render_depth(rig, PersonShape(), truth), ground)]
    return model, model.observe(depth), truth


def previous_frame_starts(truth, area, seed):
    """Per chain: the people of the previous frame moved by ~5 cm, with one person
    short, as many, one spurious person more, two short."""
    rng = np.random.default_rng(50 + seed)
    prev = truth + rng.normal(0, 0.05, truth.shape)
    extra = rng.uniform([area.xmin, area.ymin], [area.xmax, area.ymax], (1, 2))
    return [prev[1:], prev, np.vstack([prev, extra]), prev[2:]]


def throughput(model, obs, init, full: bool, proposals: int, chains: int = 1,
               heights: bool = True) -> float:
    cfg = RJMCMCConfig(n_chains=chains, burn_in=proposals, n_draws=1, thin=1, walk_sd=0.03,
                       heights=heights)
    moves = [(FullRender(m) if full else m, w) for m, w in cfg.moves()]
    sampler = RJMCMC(model, cfg, rng=1, moves=moves)
    start = time.perf_counter()
    sampler.run_frame(obs, init=init[:chains])
    return chains * (proposals + 1) / (time.perf_counter() - start)


def chains_agree(states, tol=0.05) -> bool:
    """Every chain's final configuration is the first's: same count, matched within
    ``tol`` metres."""
    ref = states[0]
    for s in states[1:]:
        if len(s) != len(ref):
            return False
        if len(s):
            d = np.hypot(*(ref[:, None] - s[None]).transpose(2, 0, 1))
            r, c = linear_sum_assignment(d)
            if d[r, c].max() > tol:
                return False
    return True


def converge(model, obs, init, seed, burn, draws, thin):
    cfg = RJMCMCConfig(n_chains=4, burn_in=burn, n_draws=draws, thin=thin, walk_sd=0.03)
    s = RJMCMC(model, cfg, rng=seed)
    r = s.run_frame(obs, init=init)
    ok = r.rhat["n_seen"] < 1.05 and chains_agree(s.states)
    return ok, r


def main() -> None:
    model, obs, truth = scene()
    at_mode = [truth] * 4
    moving = previous_frame_starts(truth, model.area, 0)
    throughput(model, obs, at_mode, False, 200)  # compile
    inc = max(throughput(model, obs, at_mode, False, 6000) for _ in range(2))
    burn = max(throughput(model, obs, moving, False, 800, chains=4) for _ in range(2))
    full = throughput(model, obs, at_mode, True, 300)
    print(f"reference scene: 3 cameras 376x240, {N_PEOPLE} people, robust loss, one core")
    print(f"RJMCMC proposals/s at the mode   {inc:7.0f}   full re-render {full:5.0f}   "
          f"ratio {inc / full:5.1f}x   (target >= 5000/s)")
    print(f"RJMCMC proposals/s in burn-in    {burn:7.0f}   ratio {burn / full:5.1f}x")

    scenes = [scene(seed) for seed in range(10)]
    # The people of the true configuration the count counts (in view: see
    # RJMCMCConfig.min_seen_fraction); a few are hidden behind others in every camera.
    in_view = [int(RJMCMC(m).in_view(o, t).sum()) for m, o, t in scenes]
    print(f"people in view in the true configurations: {in_view} (of {N_PEOPLE})")
    budgets = [(300, 50, 4), (500, 75, 4), (800, 100, 4)]
    print(f"count convergence over {len(scenes)} scenes (4 chains, R-hat(n) < 1.05 and the "
          "chains' final configurations agree within 5 cm; target < 1 s):")
    for burn_in, draws, thin in budgets:
        for name in ("warm", "cold"):
            secs, conv, right, right_seen, p_true = [], [], [], [], []
            for seed, (m, o, t) in enumerate(scenes):
                init = previous_frame_starts(t, m.area, seed) if name == "warm" else None
                ok, r = converge(m, o, init, seed, burn_in, draws, thin)
                secs.append(r.seconds)
                conv.append(ok)
                right.append(r.mode == len(t))
                right_seen.append(r.mode == in_view[seed])
                p_true.append(r.count_probs[in_view[seed]])
            print(f"  {name} burn-in {burn_in:4d} + {draws:3d} x {thin} per chain: "
                  f"{np.median(secs):5.2f} s/frame (max {max(secs):5.2f})  "
                  f"converged {np.mean(conv):4.0%}  mode right {np.mean(right):4.0%} "
                  f"(of the people in view {np.mean(right_seen):4.0%})  "
                  f"mean P(count in view) {np.mean(p_true):.2f}")


if __name__ == "__main__":
    main()
