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
    from teacher_drake.scene_geometry import footprint_polygon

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
