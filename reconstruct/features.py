"""SIFT features of the kept frames into a COLMAP database, numbered in the video's order, on several processes.

COLMAP numbers the images in the order its extraction threads finish them, and the mapping goes by those numbers, so
one extraction thread is what makes a run repeatable (SfmConfig.repeatable). Here the frames are cut into contiguous
parts, each part is extracted on one thread in its own process and its own database, and the parts are appended to the
first in order: the database holds the same images, ids, keypoints and descriptors as one thread's, in a fraction of the
time (tests/reconstruct/test_recon_features.py).
"""

from __future__ import annotations

import os
from pathlib import Path

from reconstruct import processes

MIN_FRAMES_PER_PART = 8
"""Fewer frames than this per part are not worth a process (its start costs about a second)."""


def parts_for(num_frames: int, num_threads: int) -> list[slice]:
    """Contiguous parts of ``num_frames`` frames, one per process: ``num_threads`` of them (-1 or 0: the machine's
    cores), fewer when a part would hold under MIN_FRAMES_PER_PART frames."""
    workers = (os.cpu_count() or 1) if num_threads <= 0 else num_threads
    count = max(1, min(workers, num_frames // MIN_FRAMES_PER_PART))
    edges = [round(k * num_frames / count) for k in range(count + 1)]
    return [slice(a, b) for a, b in zip(edges[:-1], edges[1:])]


def extract(database: Path, image_dir: Path, names: list[str], camera_model: str, max_num_features: int, first_octave: int, num_threads: int,
            repeatable: bool = True) -> None:
    """SIFT features of the images ``names`` (in ``image_dir``) into ``database`` (one shared camera of
    ``camera_model``), image ids following the order of ``names``; on up to ``num_threads`` processes (:func:`parts_for`).
    Not ``repeatable``: one COLMAP extraction on ``num_threads`` threads, ids in the order the threads finish."""
    database = Path(database)
    args = (image_dir, camera_model, max_num_features, first_octave)
    if not repeatable:
        _extract_part(database, names, *args, num_threads=num_threads)
        return
    parts = parts_for(len(names), num_threads)
    others = [database.with_name(f"{database.stem}.part{k}.db") for k in range(1, len(parts))]
    if not others:
        _extract_part(database, names, *args)
        return
    for path in others:
        path.unlink(missing_ok=True)
    # The first part here, the others at the same time in their own processes.
    running = processes.Running("reconstruct.features:_extract_in_child", [(path, names[part], *args) for path, part in zip(others, parts[1:])])
    try:
        _extract_part(database, names[parts[0]], *args)
    except BaseException:
        running.stop()
        raise
    running.results()
    for path in others:
        append(database, path)
        path.unlink()


def _extract_in_child(*args) -> None:
    """:func:`_extract_part` in a child process, with COLMAP's per-image log lines off."""
    import pycolmap

    pycolmap.logging.minloglevel = max(pycolmap.logging.minloglevel, 1)
    _extract_part(*args)


def _extract_part(database: Path, names: list[str], image_dir: Path, camera_model: str, max_num_features: int, first_octave: int, num_threads: int = 1) -> None:
    import pycolmap

    reader = pycolmap.ImageReaderOptions()
    reader.camera_model = camera_model
    extraction = pycolmap.FeatureExtractionOptions()
    extraction.num_threads = num_threads
    extraction.sift.max_num_features = max_num_features
    extraction.sift.first_octave = first_octave
    pycolmap.extract_features(database, image_dir, image_names=names, camera_mode=pycolmap.CameraMode.SINGLE,
                              reader_options=reader, extraction_options=extraction, device=pycolmap.Device.cpu)


def append(database: Path, part: Path) -> None:
    """Append the images of database ``part`` (in their id order), with their keypoints and descriptors, to
    ``database``'s one camera and rig, a frame each, as COLMAP's extraction writes them."""
    import pycolmap

    with pycolmap.Database.open(str(part)) as src, pycolmap.Database.open(str(database)) as dst:
        camera_id = next(iter(dst.read_all_cameras())).camera_id
        rig_id = next(iter(dst.read_all_rigs())).rig_id
        for image in sorted(src.read_all_images(), key=lambda im: im.image_id):
            image_id = dst.write_image(pycolmap.Image(name=image.name, camera_id=camera_id))
            frame = pycolmap.Frame()
            frame.rig_id = rig_id
            frame.add_data_id(pycolmap.data_t(pycolmap.sensor_t(pycolmap.SensorType.CAMERA, camera_id), image_id))
            dst.write_frame(frame)
            dst.write_keypoints(image_id, src.read_keypoints(image.image_id))
            dst.write_descriptors(image_id, src.read_descriptors(image.image_id))


