"""SfM refuses videos it cannot reconstruct with a message naming the cause and a remedy."""

import json

import cv2
import numpy as np
import pytest

from reconstruct.config import SfmConfig
from reconstruct.errors import ReconstructionError
from reconstruct.frames import FRAMES_JSON, IMAGES_DIR, frame_name
from reconstruct.sfm import main

pytest.importorskip("pycolmap")


def write_frames(folder, images):
    (folder / IMAGES_DIR).mkdir(parents=True)
    records = []
    for k, img in enumerate(images):
        cv2.imwrite(str(folder / IMAGES_DIR / frame_name(k)), img)
        records.append({"name": frame_name(k), "frame_index": k, "timestamp_s": k / 10})
    (folder / FRAMES_JSON).write_text(json.dumps({"frames": records, "num_decoded": len(images), "image_scale": 1.0}))
    return folder / FRAMES_JSON


def test_featureless_video(tmp_path):
    frames = write_frames(tmp_path / "f", [np.full((120, 160, 3), 128, np.uint8) for _ in range(10)])
    with pytest.raises(ReconstructionError, match="featureless.*(texture|light)"):
        main(SfmConfig(num_threads=1), frames, tmp_path / "sfm")


def test_unrelated_frames_have_too_few_matches(tmp_path):
    rng = np.random.default_rng(0)
    images = [cv2.resize((rng.random((60, 80, 3)) * 255).astype(np.uint8), (320, 240), interpolation=cv2.INTER_NEAREST) for _ in range(10)]
    frames = write_frames(tmp_path / "f", images)
    with pytest.raises(ReconstructionError, match="too few matches.*Move more slowly"):
        main(SfmConfig(num_threads=1), frames, tmp_path / "sfm")
