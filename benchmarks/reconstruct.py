"""Stage timings and accuracy of ``dcbf reconstruct`` on a rendered video of the seeded test room.

The video (reconstruct.synthetic: 6 m x 5 m room, three obstacles, textured
walls and floor, a 0.4 m ArUco marker) is rendered with teacher_drake.world.render,
reconstructed with the default pipeline settings (scale from the marker), and
compared with the truth after a similarity alignment of the camera centres.
Baseline (the targets the round-trip test enforces at 48 frames): >= 95 %
frames registered, camera centres within 2 cm, floor normal within 1 deg,
scale within 2 %, every obstacle footprint IoU >= 0.5; the whole run in under
3 minutes on 2 cores at 120 frames.

    python benchmarks/reconstruct.py            # 120 frames
    python benchmarks/reconstruct.py --quick    # 48 frames (the round-trip test's video)

Prints JSON (timings per stage, registration, accuracy), then a one-line summary.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import tempfile
import time
from pathlib import Path

# Run as a script, this file's folder comes first on sys.path and its own name
# would shadow the ``reconstruct`` package: drop that entry.
sys.path[:] = [p for p in sys.path if Path(p or ".").resolve() != Path(__file__).resolve().parent]


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--quick", action="store_true", help="48 frames instead of 120")
    parser.add_argument("--frames", type=int, help="frame count (overrides --quick)")
    parser.add_argument("--seed", type=int, default=0, help="test room and trajectory seed")
    parser.add_argument("--keep", type=Path, help="write the video and the twin here instead of a temporary folder")
    args = parser.parse_args(argv)

    from reconstruct.config import FramesConfig, ReconstructConfig, ScaleConfig
    from reconstruct.evaluate import compare
    from reconstruct.pipeline import run
    from reconstruct.synthetic import render_video
    from teacher_drake.world.scene_geometry import footprint_polygon

    num_frames = args.frames or (48 if args.quick else 120)
    with tempfile.TemporaryDirectory() as tmp:
        root = args.keep or Path(tmp)
        start = time.perf_counter()
        video = render_video(root, num_frames=num_frames, seed=args.seed)
        render_s = time.perf_counter() - start
        conf = ReconstructConfig(frames=FramesConfig(num_frames=num_frames), scale=ScaleConfig(aruco_size_m=video.marker_size_m))
        start = time.perf_counter()
        report = json.loads(run(conf, video.video, root / "twin", quiet=True).read_text())
        total_s = time.perf_counter() - start
        sfm_detail = json.loads((root / "twin" / "work" / "sfm" / "sfm.json").read_text())["timings"]
    truth = {ob.name: footprint_polygon(ob) for ob in video.scene.obstacles if ob.name in video.objects}
    accuracy = compare(report, video.X_WC, truth)
    result = {
        "frames": num_frames,
        "seed": args.seed,
        "cores": len(os.sched_getaffinity(0)),
        "render_video_s": render_s,
        "reconstruct_s": total_s,
        "stage_s": report["timings_s"],
        "sfm_detail_s": sfm_detail,
        "registered": report["frames"]["registered"],
        "points": report["sfm"]["points"],
        "mean_reprojection_error_px": report["sfm"]["mean_reprojection_error_px"],
        "scale": report["scale"],
        "accuracy": accuracy,
    }
    print(json.dumps(result, indent=2))
    ious = accuracy["obstacle_iou"]
    print(
        f"reconstruct {num_frames} frames in {total_s:.0f} s on {result['cores']} cores: "
        f"{accuracy['registered_fraction']:.0%} registered, centres <= {100 * accuracy['center_error_max_m']:.2f} cm, "
        f"floor {accuracy['floor_normal_error_deg']:.2f} deg, scale {100 * accuracy['scale_error']:.2f} %, "
        f"footprint IoU >= {min(ious.values()):.2f}",
        file=sys.stdout,
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
