"""What per-person heights cost the renderer and RJMCMC (issue 19).

Prints single-person incremental updates per second (``SceneRenderer.propose`` of one
slot by ~5 cm) on the reference scene with everyone of the one default shape, and with
everyone of their own height (each proposal also changing the person's height by
~1 cm, so its shape row is rebuilt), measured in the same run, and their ratio (the
issue's budget: at most 20 % dearer).  Then RJMCMC proposals per second at the mode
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

    def fixed():
        fixed.i = (fixed.i + 1) % len(moves)
        k = fixed.i % 10
        renderer.propose([k], renderer.positions[k] + moves[fixed.i])
    fixed.i = 0

    def with_heights():
        with_heights.i = (with_heights.i + 1) % len(moves)
        k = with_heights.i % 10
        renderer.propose([k], renderer.positions[k] + moves[with_heights.i],
                         new_heights=[heights[k] + steps[with_heights.i]])
    with_heights.i = 0

    renderer.set_people(truth)  # everyone of the default shape
    renderer.shapes[:] = PersonShape().as_array(renderer.capacity)
    renderer.set_people(truth)
    r_fixed = rate(fixed, 2.0, repeats=8)
    renderer.set_people(truth, heights)
    r_heights = rate(with_heights, 2.0, repeats=8)
    print(f"incremental updates/s (one person): one shape {r_fixed:8.0f}   own heights "
          f"{r_heights:8.0f}   cost ratio {r_fixed / r_heights:5.2f}  (budget <= 1.20)")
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
