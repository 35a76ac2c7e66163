"""Dense footprints rest on surface points with column support (reconstruct.obstacles.dense_geometry.column_supported; W, m).

A 1.1 x 0.45 m box, 0.775 m tall, as the fusion sees it: one surface point per occupied 5 cm voxel (the mean of the
hits in it) over its four side faces from 0.12 m up and its top. Three stray hits at its foot, 7-12 cm beyond its
ends (depth bled from the floor onto the faces' edges, as on the circling room's box), each sit alone in a voxel
column; its top is one voxel thick and must stay.
"""

import numpy as np
import pytest

from reconstruct.evaluate import polygon_iou
from reconstruct.obstacles.dense_geometry import column_supported
from reconstruct.obstacles.footprints import fit_footprint

VOXEL = 0.05
ORIGIN = np.array([-1.0, -1.0, -0.1])
HALF = np.array([0.55, 0.225])
TOP = 0.775
"""Its top, m: mid-voxel, so that the top is one voxel thick, as a top seen from above is."""
TRUTH = np.array([[-0.55, -0.225], [0.55, -0.225], [0.55, 0.225], [-0.55, 0.225]])
STRAYS = np.array([[0.65, 0.0, 0.14], [-0.67, 0.1, 0.17], [0.62, -0.15, 0.13]])


def voxel_surface(samples: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """One point per occupied voxel (the mean of the samples (S, 3) in it) and the voxel indices (M, 3)."""
    ijk = np.floor((samples - ORIGIN) / VOXEL).astype(int)
    cells, inverse = np.unique(ijk, axis=0, return_inverse=True)
    inverse = inverse.reshape(-1)
    sums = np.zeros((len(cells), 3))
    np.add.at(sums, inverse, samples)
    return sums / np.bincount(inverse)[:, None], cells


@pytest.fixture(scope="module")
def box_surface():
    """The box's voxel surface points and indices (sides 0.12 m up to the top), sampled every 1 cm, 5 mm noise."""
    rng = np.random.default_rng(0)
    s = np.arange(-1.0, 1.0001, 0.01)
    x, y, z = s * HALF[0], s * HALF[1], np.arange(0.12, TOP + 1e-9, 0.01)
    faces = [np.column_stack([np.full(len(y) * len(z), sx * HALF[0]), np.repeat(y, len(z)), np.tile(z, len(y))]) for sx in (-1, 1)]
    faces += [np.column_stack([np.repeat(x, len(z)), np.full(len(x) * len(z), sy * HALF[1]), np.tile(z, len(x))]) for sy in (-1, 1)]
    faces.append(np.column_stack([np.repeat(x, len(y)), np.tile(y, len(x)), np.full(len(x) * len(y), TOP)]))
    samples = np.vstack(faces)
    return voxel_surface(samples + rng.normal(0.0, 0.005, samples.shape))


def with_strays(points, ijk):
    return np.vstack([points, STRAYS]), np.vstack([ijk, np.floor((STRAYS - ORIGIN) / VOXEL).astype(int)])


def test_strays_alone_in_their_columns_are_dropped_and_the_footprint_matches_the_box(box_surface):
    points, ijk = with_strays(*box_surface)
    keep = column_supported(ijk, points[:, 2], 2, VOXEL)
    assert not keep[-len(STRAYS):].any()
    assert keep[: -len(STRAYS)].all()  # the box's own points (sides and its one-voxel-thick top) all stay
    assert polygon_iou(fit_footprint(points[keep, :2], TOP).polygon, TRUTH) > 0.9
    # Without the step the strays pull the footprint out past its ends.
    assert polygon_iou(fit_footprint(points[:, :2], TOP).polygon, TRUTH) < 0.85


def test_one_voxel_per_column_keeps_every_point_and_too_few_points_are_all_kept(box_surface):
    points, ijk = with_strays(*box_surface)
    assert column_supported(ijk, points[:, 2], 1, VOXEL).all()
    lone = np.array([[0, 0, 5], [3, 0, 5], [6, 0, 5], [9, 0, 2]])
    assert column_supported(lone, np.array([0.3, 0.15, 0.15, 0.15]), 2, VOXEL).all()  # 1 would be left: a footprint needs 3
