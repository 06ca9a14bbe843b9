"""What per-person heights cost the renderer and RJMCMC (issue 19).

Prints single-person incremental updates per second (``SceneRenderer.propose`` of one
slot by ~5 cm) on the reference scene with everyone of the one default shape, with
everyone of the default height but each proposal also changing the person's height by
~1 cm (its shape row rebuilt: what the per-person shapes cost, like for like), and
with everyone of their own height (1.1-2.0 m: fewer pixels than 1.74 m people, so
cheaper), in alternating rounds of the same run, and their ratios (the issue's
budget: at most 20 % dearer).  Then RJMCMC proposals per second at the mode
of ``bench_rjmcmc``'s reference scene (10 people, robust loss), heights in the state
against a fixed shape (``RJMCMCConfig(heights=False)``), alternating runs of the
same seed.  Rates are the best of several windows.

    NUMBA_NUM_THREADS=1 python benchmarks/bench_heights.py
"""
from __future__ import annotations

import numpy as np

from bayestrack.models import PersonShape
from bayestrack.render import CameraPack, SceneRenderer

from bench_rjmcmc import scene, throughput
from common import crowd, rate, reference_rig


def main() -> None:
    rng = np.random.default_rng(0)
    rig = reference_rig()
    pack = CameraPack(rig)
    truth = crowd(rng, 10, rig.area)
    heights = rng.uniform(1.1, 2.0, len(truth))
    empty = np.minimum(np.concatenate([c.ground_depth().ravel() for c in rig]), 10.0)
    renderer = SceneRenderer(pack, PersonShape(), capacity=16)
    renderer.set_observation(empty, empty, np.ones(pack.n_pixels))
    renderer.set_people(truth, heights)
    obs = renderer.depth + rng.normal(0, 0.01, pack.n_pixels)
    renderer.set_observation(obs, empty, np.full(pack.n_pixels, 1 / 0.05 ** 2))
    moves = rng.normal(0, 0.05, (256, 2))
    steps = rng.normal(0, 0.01, 256)
    default_height = PersonShape().height

    def proposer(step_heights: bool, base_heights: np.ndarray):
        state = {"i": 0}

        def one():
            i = state["i"] = (state["i"] + 1) % len(moves)
            k = i % 10
            new_h = [base_heights[k] + steps[i]] if step_heights else None
            renderer.propose([k], renderer.positions[k] + moves[i], new_heights=new_h)
        return one

    # three scenes, measured in alternating rounds (a change of the machine's load then
    # hits all alike): everyone of the one default shape; everyone of the default
    # height but each proposal changing the height by ~1 cm (the shape row rebuilt:
    # the per-person machinery alone, like for like); everyone of their own height
    runs = {"one shape": (None, proposer(False, heights)),
            "default heights, stepped": (np.full(len(truth), default_height),
                                         proposer(True, np.full(len(truth), default_height))),
            "own heights, stepped": (heights, proposer(True, heights))}
    best = dict.fromkeys(runs, 0.0)
    for _ in range(6):
        for name, (h, fn) in runs.items():
            if h is None:
                renderer.shapes[:] = PersonShape().as_array(renderer.capacity)
                renderer.set_people(truth)
            else:
                renderer.set_people(truth, h)
            best[name] = max(best[name], rate(fn, 0.5, repeats=2))
    base = best["one shape"]
    print("incremental updates/s (one person), best of 6 alternating rounds:")
    for name, r in best.items():
        print(f"  {name:26s} {r:8.0f}   cost ratio {base / r:5.2f}"
              + ("  (budget <= 1.20)" if name != "one shape" else ""))
    rjmcmc_cost()


def rjmcmc_cost(rounds: int = 5, proposals: int = 4000) -> None:
    """RJMCMC proposals/s at the mode with and without heights in the state."""
    model, obs, truth = scene()
    # both chains start at the true state, the heights chain with the true heights
    # (the scene's people are all of the model's shape): started from the data's
    # heights instead it sits a little off the mode, where early rejection cuts fewer
    # proposals short, and the figure would price the start, not the heights
    starts = {False: truth, True: np.column_stack([truth, np.full(len(truth),
                                                                  model.shape.height)])}
    best = {True: 0.0, False: 0.0}
    for _ in range(rounds):
        for heights in (False, True):
            best[heights] = max(best[heights], throughput(model, obs, [starts[heights]],
                                                          False, proposals, heights=heights))
    print(f"RJMCMC proposals/s at the mode: fixed shape {best[False]:8.0f}   heights "
          f"{best[True]:8.0f}   cost ratio {best[False] / best[True]:5.2f}  (budget <= 1.20)")


if __name__ == "__main__":
    main()
