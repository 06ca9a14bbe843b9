"""The z-buffer renderer against independent geometry (sphere tracing of the person's
signed distance field), and the incremental update against full re-renders."""
import numpy as np
import pytest

from bayestrack.geometry import Area, Rig
from bayestrack.models import PersonShape
from bayestrack.render import CameraPack, SceneRenderer, render_depth
from bayestrack.render import kernels

from conftest import make_camera, overhead_rig


def sdf_people(points, positions, shapes):
    """Signed distance from points (N, 3) to the union of the people: an exact SDF of
    capped cylinders and spheres, a formulation the renderer shares nothing with."""
    best = np.full(len(points), np.inf)
    for (px, py), (r, hb, rh) in zip(positions, shapes):
        q = points - np.array([px, py, 0.0])
        radial = np.hypot(q[:, 0], q[:, 1]) - r
        axial = np.abs(q[:, 2] - hb / 2) - hb / 2
        outside = np.hypot(np.maximum(radial, 0), np.maximum(axial, 0))
        cyl = np.minimum(np.maximum(radial, axial), 0) + outside
        sph = np.linalg.norm(q - np.array([0, 0, hb + rh]), axis=1) - rh
        best = np.minimum(best, np.minimum(cyl, sph))
    return best


def sphere_trace(cam, positions, shapes, t_max=12.0, eps=1e-6, iters=400):
    """z-depth per pixel by marching each ray by the SDF (0 on a miss)."""
    rays = cam.rays.reshape(-1, 3)
    norm = np.linalg.norm(rays, axis=1)
    t = np.zeros(len(rays))
    hit = np.zeros(len(rays), dtype=bool)
    alive = np.ones(len(rays), dtype=bool)
    for _ in range(iters):
        idx = np.flatnonzero(alive)
        if not len(idx):
            break
        d = sdf_people(cam.center + t[idx, None] * rays[idx], positions, shapes)
        close = d < eps
        hit[idx[close]] = True
        alive[idx[close]] = False
        t[idx[~close]] += d[~close] / norm[idx[~close]]
        gone = t[idx] > t_max
        alive[idx[gone]] = False
    return np.where(hit, t, 0.0).reshape(cam.shape)


def random_rig(rng):
    """One to three cameras, overhead or front-facing, at random heights and tilts."""
    area = Area(0.0, 5.0, 0.0, 4.0)
    cams = []
    for i in range(rng.integers(1, 4)):
        if rng.random() < 0.7:
            eye = [rng.uniform(-0.5, 5.5), rng.uniform(-0.5, 4.5), rng.uniform(2.2, 4.0)]
            target = [rng.uniform(1.5, 3.5), rng.uniform(1.0, 3.0), 0.0]
        else:  # a robot's view: low, nearly horizontal
            eye = [rng.uniform(1.0, 4.0), -1.0, rng.uniform(1.0, 1.5)]
            target = [rng.uniform(1.5, 3.5), 3.0, rng.uniform(0.5, 1.2)]
        cams.append(make_camera(f"cam{i}", eye, target, 120, 90, f=rng.uniform(60, 110)))
    return Rig(tuple(cams), area)


def random_crowd(rng, n):
    positions = np.column_stack([rng.uniform(0.5, 4.5, n), rng.uniform(0.5, 3.5, n)])
    shapes = np.column_stack([rng.uniform(0.15, 0.28, n), rng.uniform(1.2, 1.7, n),
                              rng.uniform(0.09, 0.14, n)])
    return positions, shapes


@pytest.mark.parametrize("seed", range(6))
def test_matches_sphere_tracing(seed):
    rng = np.random.default_rng(seed)
    rig = random_rig(rng)
    positions, shapes = random_crowd(rng, int(rng.integers(1, 8)))
    depths, ids = render_depth(rig, shapes, positions, return_ids=True)
    both = silhouette_diff = covered = 0
    close = 0
    for cam, depth, idimg in zip(rig, depths, ids):
        ref = sphere_trace(cam, positions, shapes)
        seen, ref_seen = depth > 0, ref > 0
        assert np.array_equal(seen, idimg >= 0)
        common = seen & ref_seen
        both += common.sum()
        close += (np.abs(depth[common] - ref[common]) < 1e-3).sum()
        silhouette_diff += (seen ^ ref_seen).sum()
        covered += (seen | ref_seen).sum()
    assert both > 0
    assert close / both >= 0.999
    assert silhouette_diff / covered < 0.01


def test_single_person_exact_values():
    """Straight down onto a person: the head top, the body's top disc, the floor edge."""
    cam = make_camera("top", [0.0, 0.0, 3.0], [0.0, 0.0, 0.0], 101, 101, f=100.0)
    shape = PersonShape(0.2, 1.5, 0.12)
    (depth,), (ids,) = render_depth([cam], shape, np.zeros((1, 2)), return_ids=True)
    assert depth[50, 50] == pytest.approx(3.0 - shape.height, abs=1e-6)
    # normalised radius 0.11 passes the head (0.152 m off its centre) and meets the disc
    assert depth[50, 61] == pytest.approx(3.0 - 1.5, abs=1e-6)
    # beyond the disc's silhouette (normalised radius 0.2 / 1.5 = 0.133): nothing
    assert depth[50, 64] == 0 and ids[50, 64] == -1


def test_occlusion_nearest_wins():
    cam = make_camera("front", [0.0, -3.0, 1.0], [0.0, 0.0, 1.0], 80, 60)
    positions = np.array([[0.0, 0.0], [0.0, 1.0]])  # the second stands behind the first
    (depth,), (ids,) = render_depth([cam], PersonShape(), positions, return_ids=True)
    assert (ids == 0).sum() > 0
    # the one behind is taller than nothing only above the front one's head, if at all
    front_only = render_depth([cam], PersonShape(), positions[:1])[0]
    assert np.all(depth[ids == 0] == front_only[ids == 0])


def test_people_behind_the_camera_are_clipped():
    cam = make_camera("front", [0.0, 0.0, 1.0], [0.0, 1.0, 1.0], 60, 40)
    depth = render_depth([cam], PersonShape(), np.array([[0.0, -2.0]]))[0]
    assert not depth.any()


def _observation(rig, rng, n):
    positions, _ = random_crowd(rng, n)
    pack = CameraPack(rig)
    truth = pack.flatten(render_depth(rig, PersonShape(), positions))
    empty = np.concatenate([c.ground_depth().ravel() for c in rig])
    empty = np.minimum(empty, 10.0)
    obs = np.where(truth > 0, truth + rng.normal(0, 0.01, truth.shape), empty)
    weight = np.where(rng.random(obs.shape) < 0.05, 0.0, 1.0 / 0.05 ** 2)
    return pack, positions, obs, empty, weight


def _full_cost(pack, positions, obs, empty, weight, loss=kernels.LOSS_GAUSSIAN, kappa=0.0):
    r = SceneRenderer(pack, PersonShape(), capacity=16)
    r.set_observation(obs, empty, weight, loss, kappa)
    return r.set_people(positions)


def _observed_renderer(rng, loss):
    """A renderer of three 96 x 72 cameras set to a noisy frame of five people."""
    rig = overhead_rig(3, 96, 72)
    pack, positions, obs, empty, weight = _observation(rig, rng, 5)
    kappa = 1e-3 if loss == kernels.LOSS_ROBUST else 0.0
    r = SceneRenderer(pack, PersonShape(), capacity=16)
    r.set_observation(obs, empty, weight, loss, kappa)
    return r, positions, (obs, empty, weight, loss, kappa)


def _fresh(r, observation):
    """A renderer drawing ``r``'s people from scratch."""
    fresh = SceneRenderer(r.pack, PersonShape(), capacity=16)
    fresh.set_observation(*observation)
    fresh.set_people(r.people)
    return fresh


@pytest.mark.parametrize("seed", range(4))
@pytest.mark.parametrize("loss", [kernels.LOSS_GAUSSIAN, kernels.LOSS_ROBUST])
def test_incremental_equals_full_rerender(seed, loss):
    rng = np.random.default_rng(100 + seed)
    r, positions, observation = _observed_renderer(rng, loss)
    pack = r.pack
    obs, empty, weight, loss, kappa = observation
    start = positions + rng.normal(0, 0.3, positions.shape)
    r.set_people(start)
    for step in range(40):
        kind = rng.integers(0, 4)
        people = r.people
        slots = np.flatnonzero(r.active)
        if kind == 0 or len(slots) < 2:  # birth
            slot = r.free_slot()
            delta = r.propose([slot], rng.uniform([0.5, 0.5], [5.5, 3.5]), [True])
            new_active = r.active.copy()
            new_active[slot] = True
            new_pos = r.positions.copy()
            new_pos[slot] = r._pending[1][0]
        elif kind == 1:  # death
            slot = rng.choice(slots)
            delta = r.propose([slot], r.positions[slot], [False])
            new_active = r.active.copy()
            new_active[slot] = False
            new_pos = r.positions.copy()
        else:  # move one or two people (a split or merge touches two)
            chosen = rng.choice(slots, size=kind - 1, replace=False)
            xy = r.positions[chosen] + rng.normal(0, 0.2, (len(chosen), 2))
            delta = r.propose(chosen, xy)
            new_active = r.active.copy()
            new_pos = r.positions.copy()
            new_pos[chosen] = xy
        expected = _full_cost(pack, new_pos[new_active], obs, empty, weight, loss, kappa) \
            - r.cost
        assert delta == pytest.approx(expected, rel=1e-9, abs=1e-6)
        if rng.random() < 0.6:
            r.accept()
            fresh = _fresh(r, observation)
            assert np.array_equal(np.sort(fresh.depth), np.sort(r.depth))
            assert r.cost == pytest.approx(fresh.cost, rel=1e-9, abs=1e-6)
    del people


def _fresh_state(r, observation):
    """A renderer drawing ``r``'s people, with their heights, from scratch."""
    fresh = SceneRenderer(r.pack, PersonShape(), capacity=16)
    fresh.set_observation(*observation)
    fresh.set_people(r.state)
    return fresh


@pytest.mark.parametrize("seed", range(3))
@pytest.mark.parametrize("loss", [kernels.LOSS_GAUSSIAN, kernels.LOSS_ROBUST])
def test_incremental_with_heights_equals_full_rerender(seed, loss):
    """Proposals that change heights (alone, with a move, at a birth) price exactly
    what a full render of the new people with their new shapes costs, and an accepted
    one leaves the buffers a full render would draw."""
    rng = np.random.default_rng(500 + seed)
    r, positions, observation = _observed_renderer(rng, loss)
    obs, empty, weight, loss, kappa = observation
    r.set_people(positions + rng.normal(0, 0.1, positions.shape),
                 rng.uniform(1.0, 2.0, len(positions)))
    for step in range(30):
        slots = np.flatnonzero(r.active)
        kind = step % 3
        if kind == 0 and r.free_slot() >= 0:  # birth with a height
            chosen = [r.free_slot()]
            xyh = np.column_stack([rng.uniform([0.5, 0.5], [5.5, 3.5], (1, 2)),
                                   rng.uniform(0.9, 2.1, 1)])
        elif kind == 1:  # height only
            chosen = rng.choice(slots, size=1, replace=False)
            xyh = np.column_stack([r.positions[chosen], r.heights[chosen]
                                   + rng.normal(0, 0.15, 1)])
        else:  # move and height of two people
            chosen = rng.choice(slots, size=2, replace=False)
            xyh = np.column_stack([r.positions[chosen] + rng.normal(0, 0.1, (2, 2)),
                                   r.heights[chosen] + rng.normal(0, 0.1, 2)])
        delta = r.propose(chosen, xyh, [True] * len(chosen))
        new_state = {k: row for k, row in zip(np.flatnonzero(r.active), r.state)}
        new_state.update({int(k): row for k, row in zip(chosen, xyh)})
        truth = np.array([new_state[k] for k in sorted(new_state)])
        expected = _full_cost(r.pack, truth, obs, empty, weight, loss, kappa) - r.cost
        assert delta == pytest.approx(expected, rel=1e-9, abs=1e-6)
        for margin in (-5.0, 1e-6):
            priced = r.propose(chosen, xyh, [True] * len(chosen), limit=delta + margin)
            assert priced == (delta if margin > 0 else priced)
            assert priced == delta or priced == np.inf
        r.propose(chosen, xyh, [True] * len(chosen))
        r.accept()
        assert np.allclose(r.heights[chosen], xyh[:, 2], atol=1e-12)
        fresh = _fresh_state(r, observation)
        assert np.array_equal(np.sort(fresh.depth), np.sort(r.depth))
        assert r.cost == pytest.approx(fresh.cost, rel=1e-9, abs=1e-6)


def test_positions_only_keep_the_default_shape():
    """The (n, 2) form renders the base shape; its height in a third column is the
    same rendering bit for bit."""
    rng = np.random.default_rng(9)
    r, positions, observation = _observed_renderer(rng, kernels.LOSS_GAUSSIAN)
    c2 = r.set_people(positions)
    d2 = r.depth.copy()
    c3 = r.set_people(np.column_stack([positions, np.full(len(positions),
                                                          PersonShape().height)]))
    assert c2 == c3 and np.array_equal(d2, r.depth)
    assert np.array_equal(r.shapes[:len(positions)], PersonShape().as_array(len(positions)))


def test_cost_matches_direct_sum():
    rng = np.random.default_rng(7)
    rig = overhead_rig(2, 80, 60)
    pack, positions, obs, empty, weight = _observation(rig, rng, 4)
    r = SceneRenderer(pack, PersonShape())
    r.set_observation(obs, empty, weight)
    cost = r.set_people(positions + 0.05)
    synth = pack.flatten(render_depth(rig, PersonShape(), positions + 0.05))
    synth = np.where(synth > 0, np.minimum(synth, empty), empty)
    direct = 0.5 * np.sum(weight * (obs - synth) ** 2) - 0.5 * np.sum(weight * (obs - empty) ** 2)
    assert cost == pytest.approx(direct, rel=1e-9)
    assert r.empty_cost == pytest.approx(0.5 * np.sum(weight * (obs - empty) ** 2), rel=1e-12)


def test_distortion_bounding_boxes_stay_bounds():
    dist = [-0.25, 0.08, 0.001, -0.001, 0.0]
    cam = make_camera("wide", [1.0, 1.0, 3.0], [2.5, 2.0, 0.0], 120, 90, f=70, dist=dist)
    rng = np.random.default_rng(3)
    positions, shapes = random_crowd(rng, 6)
    (depth,) = render_depth([cam], shapes, positions)
    ref = sphere_trace(cam, positions, shapes)
    common = (depth > 0) & (ref > 0)
    assert common.sum() > 0
    assert ((depth > 0) ^ (ref > 0)).sum() / ((depth > 0) | (ref > 0)).sum() < 0.01


@pytest.mark.parametrize("seed", range(3))
@pytest.mark.parametrize("loss", [kernels.LOSS_GAUSSIAN, kernels.LOSS_ROBUST])
def test_early_rejection_is_exact(seed, loss):
    """A limit never changes a price it lets through, and cuts only proposals whose
    full price is above it; a cut proposal leaves the renderer as it was."""
    rng = np.random.default_rng(300 + seed)
    r, positions, observation = _observed_renderer(rng, loss)
    r.set_people(positions + rng.normal(0, 0.05, positions.shape))
    cuts = 0
    for step in range(30):
        slots = np.flatnonzero(r.active)
        if step % 3 == 0:
            chosen, xy, act = [r.free_slot()], rng.uniform([0.5, 0.5], [5.5, 3.5], (1, 2)), [True]
        else:
            chosen = rng.choice(slots, size=1 + step % 2, replace=False)
            xy, act = r.positions[chosen] + rng.normal(0, 0.1, (len(chosen), 2)), None
        full = r.propose(chosen, xy, act)
        for margin in (-200.0, -5.0, -1e-6, 1e-6, 5.0):
            priced = r.propose(chosen, xy, act, limit=full + margin)
            if margin > 0:
                assert priced == full  # bit for bit: the same sums in the same order
            elif priced == np.inf:
                cuts += 1
                with pytest.raises(RuntimeError):
                    r.accept()
            else:
                assert priced == full
        assert r.propose(chosen, xy, act, limit=-np.inf) == np.inf or full == -np.inf
        if rng.random() < 0.5:
            r.propose(chosen, xy, act)
            r.accept()
            fresh = _fresh(r, observation)
            assert np.array_equal(fresh.depth, r.depth)
            assert r.cost == pytest.approx(fresh.cost, rel=1e-9, abs=1e-6)
    assert cuts > 10  # the bound is tight enough to cut clearly rejected proposals


def test_robust_cost_matches_its_formula():
    """The libm-free robust cost (what the vector loops use) against the direct
    ``-log(exp(-q) + kappa)``, over the whole range of q and of kappa."""
    rng = np.random.default_rng(0)
    for kappa in (1e-9, 6.6e-4, 0.05, 0.9):
        q = np.concatenate([np.linspace(0, 80, 400), rng.exponential(5.0, 200)])
        got = np.array([kernels.pixel_cost(np.sqrt(2 * x), 1.0, kernels.LOSS_ROBUST, kappa)
                        for x in q])
        want = -np.log(np.exp(-q) + kappa)
        assert np.max(np.abs(got - want)) < 1e-12, kappa
        assert np.all(np.diff(got[:400]) >= -1e-15)  # increasing in the residual


@pytest.mark.parametrize("seed", range(3))
def test_owned_and_silhouette_pixels_count_what_the_images_show(seed):
    """Per camera: the pixels a slot owns are those of the ids image where measured;
    the pixels it would cover alone are those of its own rendering where measured."""
    rng = np.random.default_rng(500 + seed)
    rig = overhead_rig(3, 96, 72)
    pack, positions, obs, empty, weight = _observation(rig, rng, 6)
    r = SceneRenderer(pack, PersonShape(), capacity=16)
    r.set_observation(obs, empty, weight)
    r.set_people(positions)
    own = r.owned_pixels()
    measured = pack.split(weight > 0)
    for ci, ids in enumerate(pack.split(r.ids)):
        counts = np.bincount(ids[measured[ci]] + 1, minlength=17)[1:]
        assert np.array_equal(own[ci], counts)
    for k in range(len(positions)):
        alone = render_depth(rig, PersonShape(), positions[k:k + 1])
        expected = [np.count_nonzero((d > 0) & m) for d, m in zip(alone, measured)]
        assert r.silhouette_pixels(k).tolist() == expected
        assert np.all(own[:, k] <= expected)  # others only hide


@pytest.mark.parametrize("seed", range(3))
def test_drawn_alone_pixels_are_those_of_each_person_rendered_alone(seed):
    """Each slot's count per camera is that of the slot rendered alone (its id where
    measured), the empty scene hiding what lies behind it, and the committed scene is
    left untouched; a wall in front of part of the people makes the count differ from
    the silhouette's, which ignores the empty scene (negative control)."""
    rng = np.random.default_rng(520 + seed)
    rig = overhead_rig(3, 96, 72)
    pack, positions, obs, empty, weight = _observation(rig, rng, 6)
    wall = empty.copy()
    wall[rng.random(wall.shape) < 0.5] = 2.0  # nearer than most of a person's surface
    r = SceneRenderer(pack, PersonShape(), capacity=16)
    r.set_observation(obs, wall, weight)
    r.set_people(positions)
    depth, ids = r.depth.copy(), r.ids.copy()
    got = r.drawn_alone_pixels()
    assert np.array_equal(r.depth, depth) and np.array_equal(r.ids, ids)
    assert np.all(got[:, len(positions):] == 0)
    alone = SceneRenderer(pack, PersonShape(), capacity=16)
    alone.set_observation(obs, wall, weight)
    differs = False
    for k in range(len(positions)):
        alone.set_people(positions[k:k + 1])
        want = [np.count_nonzero((i == 0) & (w > 0))
                for i, w in zip(pack.split(alone.ids), pack.split(weight))]
        assert got[:, k].tolist() == want
        differs |= r.silhouette_pixels(k).tolist() != want
    assert differs


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_segment_costs_are_summed_in_a_fixed_order(seed):
    """kernels.ordered_sum adds in the order its code states (eight lanes, the
    leftovers into lane 0, lanes combined pairwise), whoever compiles it: a
    reassociated sum, vectorised in an order the compiler chose, made the threaded and
    the serial full render differ in the last bit (issue 17).  Values of mixed
    magnitude and sign, so that another order gives another sum (checked)."""
    rng = np.random.default_rng(seed)
    x = rng.normal(0, 1, 400) * 10.0 ** rng.integers(-8, 9, 400)
    for o, n in [(0, 0), (3, 5), (1, 8), (7, 131), (0, 400)]:
        lanes = [0.0] * 8
        full = n // 8
        for q in range(full):
            for lane in range(8):
                lanes[lane] += x[o + 8 * q + lane]
        for j in range(o + 8 * full, o + n):
            lanes[0] += x[j]
        s = lanes
        want = ((s[0] + s[1]) + (s[2] + s[3])) + ((s[4] + s[5]) + (s[6] + s[7]))
        assert kernels.ordered_sum(x, o, n) == want
    # negative control: the serial order gives another sum on such values
    assert kernels.ordered_sum(x, 0, 400) != sum(x.tolist())


@pytest.mark.parametrize("seed", range(3))
def test_row_spans_equal_row_span_row_by_row(seed):
    """kernels.row_spans (every row of a box in one vector loop, the incremental
    update's first pass) gives each row the columns kernels.row_span gives it, to the
    pixel: the spans decide which pixels a proposal visits and in which order its
    change is summed, so any difference would change the bits of the change.  Random
    cameras (one distorted, whose rows keep the whole box) and people, and rows their
    rays miss; negative control: a radius 1 % larger moves some span."""
    rng = np.random.default_rng(40 + seed)
    rig = random_rig(rng)
    cams = list(rig.cameras) + [make_camera("wide", [1.0, 1.0, 3.0], [2.5, 2.0, 0.0], 120, 90,
                                            f=70, dist=[-0.25, 0.08, 0.001, -0.001, 0.0])]
    pack = CameraPack(cams)
    positions, shapes = random_crowd(rng, 8)
    out = np.zeros((pack.dims[:, 2].max(), 2, 2), dtype=np.int64)
    box = np.zeros(4, dtype=np.int64)
    rows = moved = 0
    for ci in range(len(cams)):
        cx, cy = pack.centers[ci, 0], pack.centers[ci, 1]
        for k in range(len(positions)):
            px, py = positions[k]
            rr = max(shapes[k, 0], shapes[k, 2])
            kernels.person_bbox(pack.proj, pack.dims, ci, px, py, *shapes[k], box)
            if box[0] > box[1]:
                continue
            v0, v1 = 0, pack.dims[ci, 2] - 1  # every row, the box's and others
            kernels.row_spans(pack.basis, pack.dims, ci, v0, v1, cx, cy, px, py, rr, box[0],
                              box[1], out, 1)
            kernels.row_spans(pack.basis, pack.dims, ci, v0, v1, cx, cy, px, py, 1.01 * rr,
                              box[0], box[1], out, 0)
            for v in range(v0, v1 + 1):
                want = kernels.row_span(pack.basis, pack.dims, ci, v, cx, cy, px, py, rr,
                                        box[0], box[1])
                assert tuple(out[v, 1]) == want
                rows += 1
                moved += tuple(out[v, 0]) != tuple(out[v, 1])
    assert rows > 500
    assert moved > 0


@pytest.mark.parametrize("seed", range(3))
def test_robust_row_change_is_summed_in_its_stated_order(seed):
    """kernels._settle_sum adds a row's changes of robust cost in the order its
    docstring states (that of the single loop that priced and summed them before, so
    that every change stays the same to the bit): serially below 12 pixels, else four
    lanes combined (l0 + l2) + (l1 + l3) and the rest in order.  Values of mixed
    magnitude and sign, so that another order gives another sum (checked)."""
    rng = np.random.default_rng(seed)
    new = rng.normal(0, 1, 400) * 10.0 ** rng.integers(-8, 9, 400)
    old = rng.normal(0, 1, 400) * 10.0 ** rng.integers(-8, 9, 400)
    for c0, i0, n in [(0, 0, 0), (3, 5, 7), (1, 2, 11), (0, 9, 12), (7, 0, 131), (0, 0, 390)]:
        x = [new[c0 + j] - old[i0 + j] for j in range(n)]
        if n < 12:
            want = 0.0
            for v in x:
                want += v
        else:
            lanes = [0.0] * 4
            full = n // 4
            for q in range(full):
                for lane in range(4):
                    lanes[lane] += x[4 * q + lane]
            want = (lanes[0] + lanes[2]) + (lanes[1] + lanes[3])
            for v in x[4 * full:]:
                want += v
        assert kernels._settle_sum(new, old, c0, i0, n) == want
    # negative control: the serial order gives another sum on such values
    x = (new[:390] - old[:390]).tolist()
    assert kernels._settle_sum(new, old, 0, 0, 390) != sum(x)


def _blocked_prefix(costs):
    """The prefix sums of one row in :func:`kernels.row_prefix`'s stated order:
    blocks of ``ROW_SUM_BLOCK`` pixels, an entry its block's first entry plus the
    block's pixels before it added in column order."""
    B = kernels.ROW_SUM_BLOCK
    out = [0.0]
    base = 0.0
    for b0 in range(0, len(costs), B):
        part = 0.0
        for x in costs[b0:b0 + B]:
            part += x
            out.append(base + part)
        base = base + part
    return out


def _check_row_sums(r):
    """Every current entry of ``r``'s row prefix sums is the stated order's sum of its
    committed costs (bit for bit) and within the allowance of the exact sum; returns
    how many rows are current to at least one pixel."""
    import math
    current = 0
    for ci, (off, width, height, _) in enumerate(r.pack.dims):
        for v in range(height):
            flag, base = _row_sums_at(r.pack.dims, ci, v)
            c = int(r._row_sums[flag])
            if c == 0:
                continue
            current += 1
            costs = r._pcost[off + v * width:off + v * width + c].tolist()
            assert r._row_sums[base:base + c + 1].tolist() == _blocked_prefix(costs)
            assert abs(r._row_sums[base + c] - math.fsum(costs)) <= \
                kernels.ROW_SUM_ALLOWANCE * (c + 2.0) ** 2 * 10.0
    return current


def _row_sums_at(dims, ci, v):
    """Where row ``v`` of camera ``ci`` keeps its count and its prefix sums
    (kernels.row_sums_size's layout)."""
    C, H, W = len(dims), int(dims[:, 2].max()), int(dims[:, 1].max())
    return ci * H + v, C * H + (ci * H + v) * (W + 1)


@pytest.mark.parametrize("seed", range(3))
def test_row_sums_stay_the_rows_prefix_sums(seed):
    """kernels.propose's row bounds read each row's prefix sums of the committed
    robust costs, brought up to date lazily and marked out of date by commits (from
    a row's first changed cost) and full renders: through a stream of moves, births,
    deaths and height changes, priced with and without limits and accepted at
    random, every current entry is what one pass over the row gives, and each row's
    bound is the pixel-by-pixel sum's (kernels._lowest_robust_change) within the
    allowance, and never above the exact one.  Negative control: a commit whose
    rows were not marked leaves entries that the check rejects."""
    import math
    rng = np.random.default_rng(700 + seed)
    r, positions, observation = _observed_renderer(rng, kernels.LOSS_ROBUST)
    r.set_people(positions + rng.normal(0, 0.05, positions.shape))
    perfect = kernels.robust_cost(0.0, math.log(r.kappa))
    lowest = perfect - 1e-9  # as kernels.propose
    cap = max(abs(math.log(r.kappa)), abs(lowest)) + 1.0
    accepted = 0
    for step in range(60):
        slots = np.flatnonzero(r.active)
        kind = step % 4
        heights = None
        if kind == 0 and len(slots) < 8:
            chosen, xy, act = [r.free_slot()], rng.uniform([0.5, 0.5], [5.5, 3.5], (1, 2)), [True]
        elif kind == 1 and len(slots) > 3:
            chosen, act = rng.choice(slots, size=1), [False]
            xy = r.positions[chosen]
        else:
            chosen = rng.choice(slots, size=1 + step % 2, replace=False)
            xy, act = r.positions[chosen] + rng.normal(0, 0.05, (len(chosen), 2)), None
            if kind == 3:
                heights = rng.uniform(1.5, 1.9, len(chosen))
        full = r.propose(chosen, xy, act, new_heights=heights)
        r.propose(chosen, xy, act, limit=full + rng.normal(0, 5), new_heights=heights)
        assert _check_row_sums(r) > 0
        if rng.random() < 0.5:
            r.propose(chosen, xy, act, new_heights=heights)
            r.accept()
            accepted += 1
            _check_row_sums(r)
        if step == 30:
            r.set_people(r.people)  # a full render: every row out of date
            assert _check_row_sums(r) == 0
    assert accepted > 10
    # each row's bound against the pixel-by-pixel sum and the exact one
    rows = 0
    for ci, (off, width, height, _) in enumerate(r.pack.dims):
        for v in range(0, height, 3):
            lo, hi = sorted(rng.integers(0, width, 2))
            row = off + v * width
            flag, base = _row_sums_at(r.pack.dims, ci, v)
            b = kernels.row_sums_bound(r._row_sums, r._pcost, flag, base, row, lo, hi, lowest,
                                       cap)
            loop = kernels._lowest_robust_change(hi - lo + 1, row + lo, r._pcost, lowest)
            # the true bound: a perfect fit's cost (without the kernel's slack) less the
            # committed costs, summed exactly
            costs = r._pcost[row + lo:row + hi + 1].tolist()
            exact = math.fsum([perfect] * len(costs) + [-x for x in costs])
            assert b <= exact
            assert b == pytest.approx(loop, rel=0, abs=1e-9)
            rows += 1
    assert rows > 50 and _check_row_sums(r) > 50
    # negative control: costs changed under current sums (a commit that did not mark
    # its rows) are caught
    H = int(r.pack.dims[:, 2].max())
    ci, v = divmod(int(np.flatnonzero(r._row_sums[:len(r.pack.dims) * H] > 8)[0]), H)
    off, width = r.pack.dims[ci, :2]
    r._pcost[off + v * width + 3] += 0.5
    with pytest.raises(AssertionError):
        _check_row_sums(r)
