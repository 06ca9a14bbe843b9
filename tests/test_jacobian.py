"""The Jacobian of the scene model against finite differences of its objective."""
import numpy as np
import pytest

from bayestrack.models import ObservationModel, SceneModel
from bayestrack.models.jacobian import prior_jacobian
from bayestrack.render import render_depth
from conftest import overhead_rig

TRUTH = np.array([[2.0, 1.5], [3.5, 2.5], [4.2, 1.2], [2.8, 3.0], [3.2, 2.9]])


def _scene(rng, observation=ObservationModel()):
    rig = overhead_rig(3, 188, 120)
    model = SceneModel(rig, observation=observation)
    depths = render_depth(rig, model.shape, TRUTH)
    depths = [np.where(d > 0, d, np.minimum(c.ground_depth(), 10.0)) + rng.normal(0, 0.02, d.shape)
              for d, c in zip(depths, rig.cameras)]
    return model, model.observe(depths)


def _fd_gradient(model, X, obs, h=0.02):
    def f(Y):
        r = model.residuals(Y, obs)
        return 0.5 * float(r @ r)

    out = np.zeros(X.size)
    for j in range(X.size):
        e = np.zeros(X.size)
        e[j] = h
        out[j] = (f(X + e.reshape(-1, 2)) - f(X - e.reshape(-1, 2))) / (2 * h)
    return out


@pytest.mark.parametrize("seed", [0, 1, 2])
@pytest.mark.parametrize("loss", ["gaussian", "robust"])
def test_gradient_matches_finite_differences(seed, loss):
    rng = np.random.default_rng(seed)
    model, obs = _scene(rng, ObservationModel(loss=loss))
    X = TRUTH + rng.normal(0, 0.12, TRUTH.shape)
    J = model.jacobian(X, obs)
    r = model.residuals(X, obs)
    assert J.shape == (len(r), X.size)
    g = J.T @ r
    fd = _fd_gradient(model, X, obs, h=0.01 + 0.01 * seed)
    cos = g @ fd / (np.linalg.norm(g) * np.linalg.norm(fd))
    # The half-and-half edge split makes J^T r the mean edge-crossing cost for the
    # Gaussian loss, and the robust loss's edge rows price the jump by the residual's
    # secant (its local slope vanishes across a big depth jump: measured cosine
    # 0.84-0.96 and relative error 0.39-0.64 with it, seeds 0-5; 0.99 and 0.03-0.13
    # with the secant, as the Gaussian's).
    assert cos > 0.95
    assert np.linalg.norm(g - fd) / np.linalg.norm(fd) < 0.3


def test_normal_equations_match_the_jacobian():
    rng = np.random.default_rng(5)
    model, obs = _scene(rng)
    X = TRUTH + rng.normal(0, 0.1, TRUTH.shape)
    J = model.jacobian(X, obs)
    r = model.residuals(X, obs)
    H, g, cost = model.normal_equations(X, obs)
    np.testing.assert_allclose(H, (J.T @ J).toarray(), rtol=1e-9, atol=1e-6 * np.abs(H).max())
    np.testing.assert_allclose(g, J.T @ r, rtol=1e-9, atol=1e-9 * np.abs(g).max())
    assert cost == pytest.approx(model.cost(X, obs) + model.prior_energy(X))


def test_negative_control_wrong_sign_fails():
    rng = np.random.default_rng(3)
    model, obs = _scene(rng)
    X = TRUTH + rng.normal(0, 0.12, TRUTH.shape)
    g = model.jacobian(X, obs).T @ model.residuals(X, obs)
    fd = _fd_gradient(model, X, obs)
    assert (-g) @ fd / (np.linalg.norm(g) * np.linalg.norm(fd)) < -0.9


@pytest.mark.parametrize("seed", [0, 1, 2, 3])
def test_prior_jacobian_is_exact(seed):
    rng = np.random.default_rng(seed)
    model = SceneModel(overhead_rig(1, 40, 30))
    # some people outside the area and some pairs closer than delta
    X = rng.uniform([-0.5, -0.5], [6.5, 4.5], (6, 2))
    X[1] = X[0] + [0.3, 0.2]
    r, J = prior_jacobian(model, X)
    np.testing.assert_allclose(r, model.prior_residuals(X))
    fd = np.zeros_like(J)
    h = 1e-6
    for j in range(X.size):
        e = np.zeros(X.size)
        e[j] = h
        fd[:, j] = (model.prior_residuals(X + e.reshape(-1, 2))
                    - model.prior_residuals(X - e.reshape(-1, 2))) / (2 * h)
    np.testing.assert_allclose(J, fd, rtol=1e-5, atol=1e-6)
    # the prior rows of the full Jacobian are these
    obs = model.observe([np.full((30, 40), 2.0)])
    Jfull = model.jacobian(X, obs).toarray()
    np.testing.assert_allclose(Jfull[-len(r):], J)


@pytest.mark.parametrize("heights", [False, True])
def test_prior_normal_equations_are_those_of_the_prior_jacobian(heights):
    """``prior_normal_equations`` sums its terms in a kernel: the ``J^T J``, ``J^T r``
    and ``0.5 |r|^2`` of :func:`prior_jacobian`'s rows, on states with people outside
    the area, pairs closer than the prior's range and heights off the prior's mode."""
    from bayestrack.models.jacobian import prior_normal_equations

    rng = np.random.default_rng(5)
    model = SceneModel(overhead_rig(1, 40, 30))
    for n in (0, 1, 2, 7):
        X = rng.uniform([-0.5, -0.5], [6.5, 4.5], (n, 2))
        if n > 1:
            X[0] = [-0.3, 2.0]  # outside the area
            X[1] = X[0] + [0.3, 0.2]
        if heights:
            X = np.c_[X, rng.uniform(0.9, 2.1, n)]
        r, J = prior_jacobian(model, X)
        H, g, cost = prior_normal_equations(model, X)
        if n > 1:  # the pairs and the box take part (the comparison can fail)
            assert np.any(J[2 * n:2 * n + n * (n - 1) // 2] != 0) and np.any(J[:2 * n] != 0)
        np.testing.assert_allclose(H, J.T @ J, rtol=1e-12, atol=1e-12 * (np.abs(H).max(initial=0) + 1))
        np.testing.assert_allclose(g, J.T @ r, rtol=1e-12, atol=1e-12 * (np.abs(g).max(initial=0) + 1))
        assert cost == pytest.approx(0.5 * r @ r, rel=1e-12, abs=1e-300)


@pytest.mark.parametrize("seed", [0, 1])
def test_block_normal_equations_exact_for_visited_people(seed):
    """Visiting a subset of people gives their rows of J^T J and J^T r exactly."""
    from bayestrack.models.jacobian import slot_normal_equations

    rng = np.random.default_rng(seed)
    model, obs = _scene(rng)
    X = TRUTH + rng.normal(0, 0.08, TRUTH.shape)
    r = model.renderer(obs, capacity=8)
    r.set_people(X)
    full_H, full_g = slot_normal_equations(r, np.ones(8, dtype=bool))
    visit = np.zeros(8, dtype=bool)
    visit[rng.choice(len(X), 2, replace=False)] = True
    H, g = slot_normal_equations(r, visit)
    cols = np.flatnonzero(np.repeat(visit, 2))
    np.testing.assert_allclose(H[cols], full_H[cols], rtol=1e-9, atol=1e-9 * np.abs(full_H).max())
    np.testing.assert_allclose(g[cols], full_g[cols], rtol=1e-9, atol=1e-9 * np.abs(full_g).max())
    # the full visit is the engine's J^T J
    Hm, gm, _ = model.normal_equations(X, obs)
    n2 = 2 * len(X)
    from bayestrack.models.jacobian import prior_normal_equations
    Hp, gp, _ = prior_normal_equations(model, X)
    np.testing.assert_allclose(full_H[:n2, :n2] + Hp, Hm, rtol=1e-9, atol=1e-6 * np.abs(Hm).max())
    # negative control: an unvisited person's diagonal block is missing
    other = np.flatnonzero(~visit[:len(X)])[0]
    assert H[2 * other, 2 * other] < 0.5 * full_H[2 * other, 2 * other]


HEIGHTS = np.array([1.25, 1.60, 1.95, 1.45, 1.80])


def _scene_with_heights(rng, observation=ObservationModel()):
    """A frame of people of different heights, rendered with their own shapes."""
    rig = overhead_rig(3, 188, 120)
    model = SceneModel(rig, observation=observation)
    depths = render_depth(rig, model.shape.for_heights(HEIGHTS), TRUTH)
    depths = [np.where(d > 0, d, np.minimum(c.ground_depth(), 10.0)) + rng.normal(0, 0.02, d.shape)
              for d, c in zip(depths, rig.cameras)]
    return model, model.observe(depths)


def _fd_state_gradient(model, S, obs, steps):
    def f(Y):
        r = model.residuals(Y, obs)
        return 0.5 * float(r @ r)

    out = np.zeros(S.size)
    for j in range(S.size):
        e = np.zeros(S.size)
        e[j] = steps[j % 3]
        out[j] = (f(S + e.reshape(-1, 3)) - f(S - e.reshape(-1, 3))) / (2 * steps[j % 3])
    return out


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_height_column_matches_finite_differences(seed):
    """The Jacobian's height columns (interior depth of the head and top disc, and the
    silhouette top moving) against finite differences of the objective in h."""
    rng = np.random.default_rng(40 + seed)
    model, obs = _scene_with_heights(rng)
    S = np.column_stack([TRUTH + rng.normal(0, 0.05, TRUTH.shape),
                         HEIGHTS + rng.choice([-1, 1], len(HEIGHTS)) * rng.uniform(0.04, 0.12, len(HEIGHTS))])
    J = model.jacobian(S, obs)
    r = model.residuals(S, obs)
    assert J.shape == (len(r), S.size)
    g = J.T @ r
    fd = _fd_state_gradient(model, S, obs, (0.01, 0.01, 0.01 + 0.005 * seed))
    gh, fh = g[2::3], fd[2::3]
    assert gh @ fh / (np.linalg.norm(gh) * np.linalg.norm(fh)) > 0.95
    assert np.linalg.norm(gh - fh) / np.linalg.norm(fh) < 0.3
    # every person's height gradient has the sign the data say: towards the truth
    assert np.all(np.sign(gh) == np.sign(S[:, 2] - HEIGHTS))
    # negative control: the gradient of a wrong-signed height column fails
    assert (-gh) @ fh / (np.linalg.norm(gh) * np.linalg.norm(fh)) < -0.9


def test_height_normal_equations_match_the_jacobian():
    rng = np.random.default_rng(6)
    model, obs = _scene_with_heights(rng)
    S = np.column_stack([TRUTH + rng.normal(0, 0.05, TRUTH.shape), HEIGHTS + 0.05])
    J = model.jacobian(S, obs)
    r = model.residuals(S, obs)
    H, g, cost = model.normal_equations(S, obs)
    np.testing.assert_allclose(H, (J.T @ J).toarray(), rtol=1e-9, atol=1e-6 * np.abs(H).max())
    np.testing.assert_allclose(g, J.T @ r, rtol=1e-9, atol=1e-9 * np.abs(g).max())
    # the xy block without heights is the (n, 2) problem's at the same shapes only when
    # everyone has the base height: check the layout instead, x y h per person
    assert H.shape == (3 * len(S), 3 * len(S))


@pytest.mark.parametrize("seed", [0, 1])
def test_height_prior_jacobian_is_exact(seed):
    rng = np.random.default_rng(seed)
    model = SceneModel(overhead_rig(1, 40, 30))
    S = np.column_stack([rng.uniform([-0.5, -0.5], [6.5, 4.5], (5, 2)),
                         rng.uniform(0.95, 2.05, 5)])
    S[1, :2] = S[0, :2] + [0.3, 0.2]
    r, J = prior_jacobian(model, S)
    np.testing.assert_allclose(r, model.prior_residuals(S))
    fd = np.zeros_like(J)
    h = 1e-6
    for j in range(S.size):
        e = np.zeros(S.size)
        e[j] = h
        fd[:, j] = (model.prior_residuals(S + e.reshape(-1, 3))
                    - model.prior_residuals(S - e.reshape(-1, 3))) / (2 * h)
    np.testing.assert_allclose(J, fd, rtol=1e-5, atol=1e-5)
    # half the squared height residuals is the height energy up to one constant per person
    rh = r[-5:]
    e0 = 0.5 * rh @ rh - model.prior.height.energy(S[:, 2])
    S2 = S.copy()
    S2[:, 2] = rng.uniform(0.95, 2.05, 5)
    rh2 = prior_jacobian(model, S2)[0][-5:]
    assert 0.5 * rh2 @ rh2 - model.prior.height.energy(S2[:, 2]) == pytest.approx(e0)


def _side_view_interior_check(drop_girth: bool = False) -> float:
    """Largest relative error of the height column over the pixels inside a person's
    silhouette, seen side-on (body side and head, no top disc), against central
    differences of the residuals; ``drop_girth`` zeroes the radius slope."""
    from bayestrack.geometry import Area, Rig
    from bayestrack.models import jacobian as jac
    from bayestrack.models.shape import GIRTH_SCALING, PersonShape, height_slopes
    from conftest import make_camera

    area = Area(0.0, 6.0, 0.0, 4.0)
    rig = Rig((make_camera("side", [3.0, -1.0, 1.0], [3.0, 4.0, 1.0], 240, 180),), area, 10.0)
    # the anthropometric girth (the default shape keeps every radius)
    model = SceneModel(rig, PersonShape(girth_scaling=GIRTH_SCALING))
    S = np.array([[3.05, 2.0, 1.25]])  # a child, off the optical axis
    depth = render_depth(rig, model.shape.for_heights([1.20]), S[:, :2])[0]
    obs = model.observe([np.where(depth > 0, depth, 10.0)])
    if drop_girth:
        keep = jac._height_args
        jac._height_args = lambda r, h: (bool(h), *height_slopes(r.base)[:2], 0.0)
    try:
        col = model.jacobian(S, obs).toarray()[:, 2]
    finally:
        if drop_girth:
            jac._height_args = keep
    eps = 1e-4
    ids = []
    for s in (S, S + [0, 0, eps], S - [0, 0, eps]):
        r = model.renderer(obs, capacity=2)
        r.set_people(s)
        ids.append(r.pack.split(r.ids)[0])
    inside = np.ones_like(ids[0], dtype=bool)
    for im in ids:  # the person's own pixels whose four neighbours are the person's too
        own = im == 0
        inside[1:-1, 1:-1] &= (own[1:-1, 1:-1] & own[:-2, 1:-1] & own[2:, 1:-1]
                               & own[1:-1, :-2] & own[1:-1, 2:])
    inside[[0, -1]] = False
    inside[:, [0, -1]] = False
    fd = (model.residuals(S + [0, 0, eps], obs) - model.residuals(S - [0, 0, eps], obs)) / (2 * eps)
    valid = obs.weight > 0
    rows = (np.cumsum(valid) - 1)[np.flatnonzero(inside.ravel() & valid)]
    assert len(rows) > 200  # body side and head both in view
    return float(np.max(np.abs(col[rows] - fd[rows])) / np.max(np.abs(fd[rows])))


def test_height_column_exact_on_the_body_side():
    """With girth growing with height (``girth_scaling``), the body side's interior
    depth moves with h, and the kernel's radius slope makes that exact; negative
    control: without it, the side pixels are off."""
    assert _side_view_interior_check() < 1e-3
    assert _side_view_interior_check(drop_girth=True) > 0.05


def _drawn_scene(seed, heights):
    """``(model, obs, X, renderer)``: the reference frame, people near the truth (with
    heights, if asked) drawn on a renderer of their own."""
    rng = np.random.default_rng(seed)
    model, obs = _scene(rng)
    X = TRUTH + rng.normal(0, 0.05, TRUTH.shape)
    if heights:
        X = np.column_stack([X, rng.uniform(1.6, 1.9, len(X))])
    r = model.renderer(obs, capacity=8, shared=False)
    model.show(r, X)
    return model, obs, X, r


@pytest.mark.parametrize("heights", [False, True])
def test_camera_normal_equations_are_each_cameras_alone(heights):
    """Each camera's normal equations from the one pass are, bit for bit, those of the
    whole pass with every other camera's pixels unweighted, and they sum to the
    whole; a camera's equations are not another's (negative control)."""
    from bayestrack.models.jacobian import camera_normal_equations, pixel_normal_equations

    model, obs, X, r = _drawn_scene(11, heights)
    H, g = camera_normal_equations(r, heights=heights)
    Hall, gall = pixel_normal_equations(r, heights=heights)
    d = 3 if heights else 2
    assert H.shape == (3, d * len(X), d * len(X)) and g.shape == (3, d * len(X))
    np.testing.assert_allclose(H.sum(axis=0), Hall, rtol=1e-12, atol=1e-9 * np.abs(Hall).max())
    np.testing.assert_allclose(g.sum(axis=0), gall, rtol=1e-12, atol=1e-9 * np.abs(gall).max())
    offsets = model.pack.offsets
    for c in range(3):
        w = np.zeros_like(obs.weight)
        w[offsets[c]:offsets[c + 1]] = obs.weight[offsets[c]:offsets[c + 1]]
        om = model.observation_model
        r.set_observation(obs.obs, obs.empty, w, om.loss_code, om.kappa())
        model.show(r, X)
        Hc, gc = pixel_normal_equations(r, heights=heights)
        assert np.array_equal(H[c], Hc) and np.array_equal(g[c], gc)
        assert not np.array_equal(H[(c + 1) % 3], Hc)


@pytest.mark.parametrize("heights", [False, True])
def test_slot_normal_equations_by_camera_are_the_cameras_blocks(heights):
    """The per-camera diagonal blocks that ``slot_normal_equations`` gathers in its one
    pass are, for the visited people, ``camera_normal_equations``' diagonal blocks (up
    to rounding: each is the block after its camera less the block before), and its
    ``J^T J`` is the plain pass's bit for bit; an unvisited person's blocks stay zero
    (negative control)."""
    from bayestrack.models.jacobian import camera_normal_equations, slot_normal_equations

    model, obs, X, r = _drawn_scene(12, heights)
    d = 3 if heights else 2
    visit = np.zeros(8, dtype=bool)
    visit[[0, 2, 3]] = True
    H, g, views = slot_normal_equations(r, visit, heights=heights, by_camera=True)
    H0, g0 = slot_normal_equations(r, visit, heights=heights)
    assert np.array_equal(H, H0) and np.array_equal(g, g0)
    Hc, _ = camera_normal_equations(r, heights=heights)
    assert views.shape == (3, 8, d, d)
    for k in range(len(X)):
        block = Hc[:, d * k:d * k + d, d * k:d * k + d]
        if visit[k]:
            np.testing.assert_allclose(views[:, k], block, rtol=0,
                                       atol=1e-12 * np.abs(block.sum(axis=0)).max())
            assert np.abs(block).max() > 0
        else:
            assert not np.any(views[:, k])
