"""Texturing helpers: face geometry, occlusion test, sampling."""

import numpy as np
import pytest

from reconstruct.texture import Prism, bilinear, occluded, prism_faces

SQUARE = np.array([[0, 0], [1, 0], [1, 1], [0, 1.0]])


def test_prism_faces_point_outwards_and_cover_the_prism():
    faces = prism_faces(SQUARE, 2.0)
    assert len(faces) == 5
    centroid = np.array([0.5, 0.5, 1.0])
    for face in faces:
        center = face.polygon.mean(axis=0)
        assert (center - centroid) @ face.normal > 0
        # The outline winds counter-clockwise seen from outside.
        a, b, c = face.polygon[:3]
        assert np.cross(b - a, c - a) @ face.normal > 0
    assert sum(f.u_m * f.v_m for f in faces) == pytest.approx(4 * 2.0 + 1.0)


def test_occlusion_by_a_prism_between_camera_and_target():
    camera = np.array([-2.0, 0.5, 1.0])
    prisms = [Prism(SQUARE, 0.5)]
    targets = np.array([
        [3.0, 0.5, 0.0],   # ray passes through the block below its top: hidden
        [3.0, 0.5, 2.0],   # ray passes above the block: seen
        [3.0, 3.0, 0.0],   # ray misses the block sideways: seen
        [-1.0, 0.5, 0.0],  # target in front of the block: seen
        [1.0, 0.5, 0.25],  # on the block's far face, seen through the block: hidden
    ])
    np.testing.assert_array_equal(occluded(camera, targets, prisms), [True, False, False, False, True])
    # A point on the block's own near face is not hidden by the block itself.
    assert not occluded(camera, np.array([[0.0, 0.5, 0.25]]), prisms)[0]
    assert not occluded(camera, targets, prisms, skip=0).any()


def test_bilinear_is_exact_on_a_linear_image():
    yy, xx = np.mgrid[0:20, 0:30].astype(np.float32)
    image = np.dstack([xx, yy, xx + 2 * yy])
    uv = np.array([[3.25, 4.5], [28.9, 18.1], [0.0, 0.0]])
    np.testing.assert_allclose(bilinear(image, uv), np.column_stack([uv[:, 0], uv[:, 1], uv[:, 0] + 2 * uv[:, 1]]), atol=1e-4)
