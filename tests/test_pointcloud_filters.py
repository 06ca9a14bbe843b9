"""Voxel grid, pass-through and statistical outlier removal against direct numpy."""
import numpy as np
import pytest

from bayestrack.geometry import Camera
from bayestrack.pointcloud.cloud import depth_to_cloud
from scipy.spatial import cKDTree

from bayestrack.pointcloud.filters import (depth_voxel_grid, knn_distances, pass_through,
                                           pixels_of_voxel_groups, points_of_voxel_groups,
                                           statistical_outlier_removal, voxel_grid)


def _numpy_voxels(points, leaf):
    """Reference: group by integer voxel coordinates with np.unique."""
    ijk = np.floor(points / leaf).astype(np.int64)
    keys, inverse = np.unique(ijk, axis=0, return_inverse=True)
    inverse = inverse.ravel()
    counts = np.bincount(inverse)
    cent = np.stack([np.bincount(inverse, weights=points[:, a]) for a in range(3)], 1)
    return keys, cent / counts[:, None], counts, inverse


@pytest.mark.parametrize("seed", [0, 1, 2, 3])
def test_voxel_grid_matches_numpy(seed):
    rng = np.random.default_rng(seed)
    pts = rng.normal(0, 1.5, size=(5000, 3)) + rng.uniform(-5, 5, 3)
    leaf = rng.uniform(0.05, 0.4)
    vg = voxel_grid(pts, leaf)
    keys, cent, counts, inverse = _numpy_voxels(pts, leaf)
    assert len(vg) == len(keys)
    # Same partition of the points: map our voxel ids to numpy's.
    mapping = np.full(len(vg), -1)
    mapping[vg.inverse] = inverse
    assert np.array_equal(mapping[vg.inverse], inverse)
    assert len(np.unique(mapping)) == len(vg)
    np.testing.assert_allclose(vg.centroids, cent[mapping], atol=1e-12)
    np.testing.assert_array_equal(vg.counts, counts[mapping])
    # The representative is a member of its voxel and the member nearest the centroid.
    assert np.array_equal(vg.inverse[vg.representative], np.arange(len(vg)))
    d_rep = np.linalg.norm(pts[vg.representative] - vg.centroids, axis=1)
    d_all = np.linalg.norm(pts - vg.centroids[vg.inverse], axis=1)
    best = np.full(len(vg), np.inf)
    np.minimum.at(best, vg.inverse, d_all)
    np.testing.assert_allclose(d_rep, best)
    np.testing.assert_allclose(vg.z2_sum, np.bincount(vg.inverse, weights=pts[:, 2] ** 2))


def test_voxel_grid_drops_non_finite_and_rejects_bad_leaf():
    pts = np.array([[0.01, 0.01, 0.01], [np.nan, 0, 0], [0.02, 0.02, 0.02], [1, 1, np.inf]])
    vg = voxel_grid(pts, 0.1)
    assert len(vg) == 1 and vg.counts[0] == 2
    assert list(vg.inverse) == [0, -1, 0, -1]
    with pytest.raises(ValueError):
        voxel_grid(pts, 0.0)


def _camera(w=64, h=48, f=60.0):
    K = np.array([[f, 0, (w - 1) / 2], [0, f, (h - 1) / 2], [0, 0, 1]])
    return Camera("c", w, h, K, np.eye(3), np.zeros(3))


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_depth_voxel_grid_equals_voxel_grid_of_cloud(seed):
    rng = np.random.default_rng(seed)
    cam = _camera()
    depth = rng.uniform(0.3, 6.0, cam.shape).astype(np.float32)
    depth[rng.random(cam.shape) < 0.2] = 0
    depth[rng.random(cam.shape) < 0.05] = np.nan
    vg = depth_voxel_grid(depth, cam.normalized_coordinates, 0.1, 0.5, 5.0)
    cloud = depth_to_cloud(cam, depth, min_depth=0.5, max_depth=5.0)
    ref = voxel_grid(cloud.points, 0.1)
    np.testing.assert_allclose(vg.centroids, ref.centroids, atol=1e-9)
    np.testing.assert_array_equal(vg.counts, ref.counts)
    # Indices are flat pixel indices: map the cloud's point indices to pixels.
    flat = cloud.flat_index
    np.testing.assert_array_equal(vg.representative, flat[ref.representative])
    inv = np.full(depth.size, -1)
    inv[flat] = ref.inverse
    np.testing.assert_array_equal(vg.inverse, inv)
    # Pass-through: nothing outside [0.5, 5] got in.
    kept = vg.inverse >= 0
    d = depth.ravel()
    assert np.all((d[kept] >= 0.5) & (d[kept] <= 5.0))


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_depth_voxel_grid_of_smooth_surfaces_equals_voxel_grid_to_the_bit(seed):
    """Smooth surfaces (a tilted floor, a wall, holes): long runs of pixels in one voxel
    and keys shared with the row above, the cases the fused pass shortcuts; a table
    that has to grow several times (leaf 2 cm)."""
    rng = np.random.default_rng(seed)
    cam = _camera(160, 120, 140.0)
    v, u = np.mgrid[0:cam.height, 0:cam.width]
    depth = (1.0 + 4.0 * v / cam.height + 0.5 * np.sin(u / 17.0 + seed)).astype(np.float32)
    depth += rng.normal(0, 3e-3, depth.shape).astype(np.float32)
    depth[:, rng.integers(0, cam.width, 10)] = 0
    depth[rng.random(cam.shape) < 0.02] = np.nan
    for leaf in (0.02, 0.06):
        vg = depth_voxel_grid(depth, cam.normalized_coordinates, leaf, 0.5, 4.5)
        cloud = depth_to_cloud(cam, depth, min_depth=0.5, max_depth=4.5)
        ref = voxel_grid(cloud.points, leaf)
        assert len(vg) > 2048 or leaf > 0.02
        np.testing.assert_array_equal(vg.centroids, ref.centroids)
        np.testing.assert_array_equal(vg.z2_sum, ref.z2_sum)
        np.testing.assert_array_equal(vg.counts, ref.counts)
        flat = cloud.flat_index
        np.testing.assert_array_equal(vg.representative, flat[ref.representative])
        inv = np.full(depth.size, -1)
        inv[flat] = ref.inverse
        np.testing.assert_array_equal(vg.inverse, inv)


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_depth_voxel_grid_representatives_on_demand_survive_a_reused_buffer(seed):
    """The representatives are found on first access: they must be the frame's even
    when the caller has since overwritten its depth and coordinate buffers with the
    next frame's (as a reader reusing its buffers does).  Negative control: the next
    frame's own representatives differ, so a grid reading the overwritten buffers
    would fail."""
    rng = np.random.default_rng(seed)
    cam = _camera(96, 72, 80.0)
    depth = rng.uniform(0.6, 4.0, cam.shape).astype(np.float32)
    nc = np.array(cam.normalized_coordinates)  # writable, as a caller's own array
    cloud = depth_to_cloud(cam, depth, min_depth=0.5, max_depth=5.0)
    expected = cloud.flat_index[voxel_grid(cloud.points, 0.1).representative]
    vg = depth_voxel_grid(depth, nc, 0.1, 0.5, 5.0)
    depth[:] = rng.uniform(0.6, 4.0, cam.shape)
    nc[:] = nc[::-1]
    np.testing.assert_array_equal(vg.representative, expected)
    np.testing.assert_array_equal(vg.representative, expected)  # cached, same answer
    assert np.array_equal(vg.inverse[vg.representative], np.arange(len(vg)))
    other = depth_voxel_grid(depth, nc, 0.1, 0.5, 5.0)
    assert not np.array_equal(other.representative[:len(expected)], expected[:len(other)])


def test_points_of_voxel_groups():
    pts = np.array([[0.05, 0, 0], [0.5, 0, 0], [0.06, 0.01, 0], [0.55, 0, 0], [2, 2, 2]])
    vg = voxel_grid(pts, 0.1)
    label = np.array([1, 0, -1])  # voxels in order of first point
    groups = points_of_voxel_groups(vg, label, 2)
    assert [list(g) for g in groups] == [[1, 3], [0, 2]]


def test_pixels_of_voxel_groups_are_the_groups_pixels_and_depths():
    cam = _camera()
    depth = np.random.default_rng(0).uniform(0.6, 4.0, cam.shape).astype(np.float32)
    vg = depth_voxel_grid(depth, cam.normalized_coordinates, 0.2)
    label = np.arange(len(vg)) % 4 - 1  # three groups and unlabelled voxels
    flat_groups = points_of_voxel_groups(vg, label, 3)
    for flat, (rows, z) in zip(flat_groups, pixels_of_voxel_groups(vg, label, 3, depth)):
        assert rows.dtype == np.int32 and z.dtype == np.float64 and len(flat) > 0
        np.testing.assert_array_equal(rows, np.column_stack(np.unravel_index(flat, cam.shape)))
        np.testing.assert_array_equal(z, depth.ravel()[flat])


def test_pass_through():
    v = np.array([0.2, 0.5, 3.0, 8.0, 9.0, np.nan, -np.inf])
    assert list(pass_through(v, 0.5, 8.0)) == [False, True, True, True, False, False, False]


def _brute_force_sor(pts, k, m):
    d = np.linalg.norm(pts[:, None] - pts[None], axis=-1)
    np.fill_diagonal(d, np.inf)
    mean_d = np.sort(d, axis=1)[:, :k].mean(axis=1)
    return mean_d <= mean_d.mean() + m * mean_d.std(ddof=1)


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_statistical_outlier_removal_known_set(seed):
    rng = np.random.default_rng(seed)
    inliers = rng.normal(0, 0.05, size=(400, 3))
    outliers = rng.uniform(-1, 1, size=(12, 3))
    outliers += np.sign(outliers) * 1.0  # at least 1 m from the cluster
    pts = np.concatenate([inliers, outliers])
    keep = statistical_outlier_removal(pts, k=8, std_mul=1.0)
    assert not keep[400:].any()
    assert keep[:400].mean() > 0.9
    np.testing.assert_array_equal(keep, _brute_force_sor(pts, 8, 1.0))


def test_statistical_outlier_removal_small_cloud_keeps_all():
    assert statistical_outlier_removal(np.zeros((5, 3)), k=8).all()


def _kdtree_sor(pts, k, m):
    """Reference: the k-d tree implementation the grid search replaced."""
    dist, _ = cKDTree(pts).query(pts, k=k + 1)
    mean_d = dist[:, 1:].mean(axis=1)
    return dist[:, 1:], mean_d <= mean_d.mean() + m * mean_d.std(ddof=1)


@pytest.mark.parametrize("seed", [0, 1, 2, 3])
@pytest.mark.parametrize("kind", ["blob", "duplicates", "flat", "lattice"])
def test_knn_distances_equal_kdtree_to_the_bit(seed, kind):
    """The grid search returns scipy's distances exactly, so the outlier mask is the
    k-d tree's: on clouds with duplicates, a zero-thickness plane and a lattice (many
    equal distances)."""
    rng = np.random.default_rng(seed)
    pts = rng.normal(size=(2000, 3)) * rng.uniform(0.05, 3.0, 3)
    if kind == "duplicates":
        pts[:100] = pts[100:200]
    elif kind == "flat":
        pts[:, 2] = 0.5
    elif kind == "lattice":
        pts = np.round(pts / 0.06) * 0.06
    k = int(rng.integers(1, 12))
    ref, ref_mask = _kdtree_sor(pts, k, 1.5)
    assert np.array_equal(knn_distances(pts, k), ref)
    assert np.array_equal(statistical_outlier_removal(pts, k, 1.5), ref_mask)
    assert not ref_mask.all()  # the masks compared do mark outliers


def test_knn_distances_rejects_too_few_points():
    with pytest.raises(ValueError):
        knn_distances(np.zeros((3, 3)), 3)


def test_hole_z2_counts_the_pixels_inside_a_silhouette():
    """A 5x5 body (group 0, z = 2 m) with a dropped pixel inside and a notch in its
    border: the hole (4 neighbours in the body) and the notch (3) count at their
    neighbours' depth, a pixel beside the body (1 neighbour) and another group's
    pixel do not; with 4 neighbours asked only the hole counts."""
    from bayestrack.pointcloud.filters import VoxelGrid, hole_z2

    h, w = 9, 9
    depth = np.zeros((h, w))
    depth[2:7, 2:7] = 2.0
    depth[4, 4] = 0.0          # dropped inside
    depth[2, 4] = 0.0          # a notch in the top border
    depth[8, 8] = 3.0          # another group's pixel, beside nothing of the body
    inverse = np.full(h * w, -1, dtype=np.int64)
    body = (depth == 2.0).ravel()
    inverse[body] = 0          # one voxel holds the body
    inverse[8 * w + 8] = 1
    grid = VoxelGrid(np.zeros((2, 3)), np.array([body.sum(), 1]), np.zeros(2, np.int64),
                     inverse, np.zeros(2))
    labels = np.array([0, 1])
    out = hole_z2(grid, labels, 2, depth)
    np.testing.assert_allclose(out, [2 * 4.0, 0.0])
    np.testing.assert_allclose(hole_z2(grid, labels, 2, depth, min_neighbours=4), [4.0, 0.0])
    # negative control: without the holes nothing is added
    depth[4, 4] = depth[2, 4] = 2.0
    inverse[[4 * w + 4, 2 * w + 4]] = 0
    np.testing.assert_allclose(hole_z2(grid, labels, 2, depth), [0.0, 0.0])
