"""Texturing helpers: face geometry, occlusion test, sampling."""

from dataclasses import replace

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


def _two_focal_model(focals):
    """Two frames at the origin looking along +Z (COLMAP camera axes = world axes), each with its own focal length."""
    import pycolmap

    from reconstruct.model import SparseModel

    W, H = 200, 120
    cameras = tuple(pycolmap.Camera.create_from_model_name(k + 1, "SIMPLE_PINHOLE", f, W, H) for k, f in enumerate(focals))
    median = cameras[len(cameras) // 2]
    pose = np.hstack([np.eye(3), np.zeros((3, 1))])
    empty = (np.zeros((0, 2)), np.zeros(0, np.int64))
    return SparseModel(("000000.png", "000001.png"), np.arange(2), np.array([pose, pose]), np.zeros((0, 3)), np.zeros((0, 3), np.uint8),
                       np.zeros(0, np.int64), np.zeros(0), np.zeros(0), (empty, empty), median, cameras)


def test_a_model_with_a_focal_per_frame_projects_and_casts_rays_through_each_frames_own_camera():
    model = _two_focal_model([400.0, 440.0])
    point = np.array([[0.5, 0.0, 2.0]])
    for i, f in enumerate([400.0, 440.0]):
        uv = model.project(i, point)[0]
        assert uv[0, 0] == pytest.approx(100.0 + f * 0.25)
        np.testing.assert_allclose(model.rays(i, uv), [[0.25, 0.0]], atol=1e-9)  # the ray back through the same camera
    shared = replace(model, frame_cameras=())
    assert shared.camera_of(0) is shared.camera and shared.camera_of(1) is shared.camera


def test_a_face_is_baked_from_each_frame_through_its_own_focal_length():
    """A wall at Z = 2 m whose grey level rises 90 per metre along X, filmed by two frames from one place with focal
    lengths 400 and 480 px (each image made through its own camera): the baked texture is the wall's. Through the one
    shared (median) camera frame 0's samples land 20 % off along X, and half the texels were 45 grey levels off."""
    from reconstruct.model import OPENCV_TO_COLMAP_PX
    from reconstruct.texture import Face, _texel_points, bake_face, choose_views

    focals = [400.0, 480.0]
    model = _two_focal_model(focals)
    W, H = model.image_size
    grey = lambda x: 128.0 + 90.0 * x  # noqa: E731
    images = []
    for f in focals:
        u = np.arange(W) + OPENCV_TO_COLMAP_PX  # COLMAP's pixel centres
        column = grey((u - W / 2) * 2.0 / f)
        images.append(np.repeat(np.broadcast_to(column[None, :], (H, W))[:, :, None], 3, axis=2).astype(np.float32).round().astype(np.uint8))
    # 1 m x 0.4 m of the wall, X in [-0.5, 0.5], its normal towards the cameras
    origin = np.array([-0.5, -0.2, 2.0])
    face = Face(origin, np.array([1.0, 0, 0]), np.array([0, 1.0, 0]), 1.0, 0.4, np.array([0, 0, -1.0]),
                np.array([origin, origin + [1, 0, 0], origin + [1, 0.4, 0], origin + [0, 0.4, 0]]))
    texels = _texel_points(face, 40, 8)
    assert choose_views(face, model, 4) == [0, 1]
    baked = bake_face(face, texels, [0, 1], model, images, [], -1).astype(float)
    np.testing.assert_allclose(baked[..., 0], grey(texels[..., 0]), atol=1.5)
