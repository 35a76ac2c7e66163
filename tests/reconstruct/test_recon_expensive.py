"""Expensive tier: the round trip at the benchmark's 120 frames and at other seeds (``pytest -m expensive``)."""

import json

import pytest

from reconstruct.config import FramesConfig, ReconstructConfig, ScaleConfig
from reconstruct.evaluate import compare


@pytest.mark.expensive
@pytest.mark.parametrize(("num_frames", "seed"), [(120, 0), (48, 1), (48, 2), (48, 3)])
def test_round_trip_meets_every_target(tmp_path, num_frames, seed):
    from reconstruct.pipeline import run
    from reconstruct.synthetic import render_video
    from teacher_drake.world.scene_geometry import footprint_polygon

    video = render_video(tmp_path, num_frames=num_frames, seed=seed)
    conf = ReconstructConfig(frames=FramesConfig(num_frames=num_frames), scale=ScaleConfig(aruco_size_m=video.marker_size_m))
    report = json.loads(run(conf, video.video, tmp_path / "twin", quiet=True).read_text())
    truth = {ob.name: footprint_polygon(ob) for ob in video.scene.obstacles if ob.name in video.objects}
    acc = compare(report, video.X_WC, truth)
    assert acc["registered_fraction"] >= 0.95
    assert acc["center_error_max_m"] < 0.02
    assert acc["floor_normal_error_deg"] < 1.0
    assert acc["scale_error"] < 0.02
    assert min(acc["obstacle_iou"].values()) >= 0.5, acc["obstacle_iou"]


def family_twin(tmp_path, seed, obstacle_gate=True):
    """Reconstruct family room ``seed`` with the default settings (without the obstacle stage's gates: missed
    obstacles, observed shares, unseen tops, unless ``obstacle_gate``); returns (video, report) or (video, the error)."""
    from reconstruct.config import QualityConfig
    from reconstruct.errors import ReconstructionError
    from reconstruct.pipeline import run
    from reconstruct.synthetic import family_case, render_case

    room, walk = family_case(seed)
    video = render_case(tmp_path, room, walk)
    conf = ReconstructConfig(frames=FramesConfig(num_frames=48), scale=ScaleConfig(aruco_size_m=video.marker_size_m),
                             quality=QualityConfig() if obstacle_gate else QualityConfig(max_unexplained_obstacle_points=1.0, min_observed_boundary_share=0.0,
                                                                                         min_observed_obstacle_share=0.0, max_obstacle_tops_unseen=10**6,
                                                                                         max_inferred_area_share=1.0))
    try:
        return video, json.loads(run(conf, video.video, tmp_path / "twin", quiet=True).read_text())
    except ReconstructionError as err:
        return video, err


@pytest.mark.expensive
@pytest.mark.parametrize("seed", range(8))
def test_family_room_model_meets_the_targets_or_is_refused(tmp_path, seed):
    """Issue 15's bar for the model on every room of the family: 95 % registered, median camera error < 5 cm,
    up axis < 2 deg, scale < 3 % with a marker; or a non-zero exit (a ReconstructionError) naming the cause.
    The obstacle stage's gates are off here: they judge the obstacles, not the model."""
    from reconstruct.errors import LowQualityError, ReconstructionError

    video, report = family_twin(tmp_path, seed, obstacle_gate=False)
    if isinstance(report, LowQualityError):
        assert "Remedy:" in str(report) and "--accept-low-quality" in str(report)
        return
    if isinstance(report, ReconstructionError):  # SfM could not build a model: the message names the cause
        assert len(str(report)) > 40
        return
    acc = compare(report, video.X_WC, {})
    assert report["quality"]["passed"]
    assert acc["registered_fraction"] >= 0.95
    assert acc["center_error_median_m"] < 0.05
    assert acc["floor_normal_error_deg"] < 2.0
    if video.marker_size_m > 0:
        assert report["scale"]["source"] == "aruco" and acc["scale_error"] < 0.03


@pytest.mark.expensive
@pytest.mark.parametrize("seed", [0, pytest.param(6, marks=pytest.mark.xfail(
    reason="three of room 6's obstacles are in view in 0-3 frames; the observed-share gates refuse the twin", strict=True))])
def test_family_room_footprints(tmp_path, seed):
    """Every obstacle footprint IoU >= 0.5 on family rooms whose model is right (room 0, from dense depth: 0.66-0.96;
    room 6: obstacles hardly seen, so the twin is refused instead)."""
    from teacher_drake.world.scene_geometry import footprint_polygon

    video, report = family_twin(tmp_path, seed)
    truth = {ob.name: footprint_polygon(ob) for ob in video.scene.obstacles if ob.name in video.objects}
    assert not isinstance(report, Exception), report
    assert min(compare(report, video.X_WC, truth)["obstacle_iou"].values()) >= 0.5
