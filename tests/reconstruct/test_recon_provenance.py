"""A stage reuses its output only when this stage version and config made it from the same inputs (reconstruct.provenance):
a changed setting, or an earlier stage rerun, recomputes it instead of mixing a new model with old depth or obstacles.

Each stage's output is written by hand here: a stage that skips returns at once, one that recomputes reads its
(here missing or unreadable) inputs and fails."""

import json

import pytest

from reconstruct import align, frames, provenance, sfm
from reconstruct.config import FramesConfig, ScaleConfig, SfmConfig
from reconstruct.errors import ReconstructionError


def _frames_output(folder, video, conf):
    (folder / frames.IMAGES_DIR).mkdir(parents=True)
    (folder / frames.IMAGES_DIR / "000000.png").write_bytes(b"")
    made_by = provenance.made_by(frames.STAGE_VERSION, conf, {"video": provenance.video_identity(video)})
    (folder / frames.FRAMES_JSON).write_text(json.dumps({"frames": [{"name": "000000.png"}], "made_by": made_by}))
    return folder / frames.FRAMES_JSON


def test_frames_are_reused_only_from_the_same_video_and_config(tmp_path):
    video = tmp_path / "room.mp4"
    video.write_bytes(b"not a video")
    out = tmp_path / "frames"
    index = _frames_output(out, video, FramesConfig())
    assert frames.main(FramesConfig(), video, out) == index
    with pytest.raises(ReconstructionError, match="cannot open"):
        frames.main(FramesConfig(num_frames=48), video, out)
    _frames_output(tmp_path / "again", video, FramesConfig())
    video.write_bytes(b"another video, longer")
    with pytest.raises(ReconstructionError, match="cannot open"):
        frames.main(FramesConfig(), video, tmp_path / "again")


def test_sfm_is_reused_only_from_the_same_frames_and_config_and_align_follows_it(tmp_path):
    video = tmp_path / "room.mp4"
    video.write_bytes(b"not a video")
    frames_json = _frames_output(tmp_path / "frames", video, FramesConfig())
    out = tmp_path / "sfm"
    (out / sfm.MODEL_DIR).mkdir(parents=True)
    (out / sfm.MODEL_DIR / "images.bin").write_bytes(b"")
    made_by = provenance.made_by(sfm.STAGE_VERSION, SfmConfig(), {"frames": frames_json}, exclude=("num_threads",))
    (out / sfm.SFM_JSON).write_text(json.dumps({"made_by": made_by}))
    assert sfm.main(SfmConfig(), frames_json, out) == out / sfm.SFM_JSON
    assert sfm.main(SfmConfig(num_threads=1), frames_json, out) == out / sfm.SFM_JSON  # threads do not change the model
    with pytest.raises(ReconstructionError, match="could not read 1 of 1 frames"):
        sfm.main(SfmConfig(overlap=5), frames_json, out)

    align_json = tmp_path / "align" / align.ALIGN_JSON
    align_json.parent.mkdir()
    align_made_by = provenance.made_by(align.STAGE_VERSION, ScaleConfig(), {"sfm": out / sfm.SFM_JSON})
    align_json.write_text(json.dumps({"made_by": align_made_by}))
    assert align.main(ScaleConfig(), frames_json, out, align_json.parent) == align_json
    # The SfM stage made its model again (another config): the alignment of the old one is recomputed.
    (out / sfm.SFM_JSON).write_text(json.dumps({"made_by": {**made_by, "config": {**made_by["config"], "overlap": 5}}}))
    with pytest.raises(ValueError, match="do not exist"):  # it reads the (here empty) model again
        align.main(ScaleConfig(), frames_json, out, align_json.parent)
