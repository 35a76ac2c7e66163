"""Open3D's scalable TSDF (``o3d.t.geometry.VoxelBlockGrid``, voxel hashing, on the CPU) over depth maps given in an
.npz; the reference side of ``fusion_open3d.py``. (The legacy ``ScalableTSDFVolume`` of open3d-cpu 0.20 extracted no
surface at all here, not even from a plane seen head-on three times.)

Run by that benchmark with an interpreter that has Open3D (``pip install open3d-cpu``; its wheel also pulls
plotly, dash, flask, pandas and scikit-learn, and needs the system's libusb-1.0, so it is not a project
dependency). Needs numpy and open3d only.

    python open3d_tsdf.py IN.npz OUT.npz

IN: ``depth`` (N, H, W) float32 m along +z_C (0: none), ``K`` (3, 3), ``cam_from_world`` (N, 3, 4) [R | t] into W,
``voxel_m``, ``sdf_trunc_m``, ``max_depth_m``, ``weight_threshold``. OUT: ``surface`` (P, 3) the zero crossings
(extract_point_cloud at that weight), ``voxels`` (V, 3) the centres of the voxels holding any weight (those within the
truncation band of a depth), ``seconds`` (integration wall time), ``version``.
"""

from __future__ import annotations

import sys
import time

import numpy as np


def main(argv: list[str]) -> int:
    import open3d as o3d

    data = np.load(argv[0])
    depth, K, cam_from_world = data["depth"], data["K"], data["cam_from_world"]
    voxel, trunc, max_depth = float(data["voxel_m"]), float(data["sdf_trunc_m"]), float(data["max_depth_m"])
    device = o3d.core.Device("CPU:0")
    grid = o3d.t.geometry.VoxelBlockGrid(attr_names=("tsdf", "weight"), attr_dtypes=(o3d.core.float32, o3d.core.float32),
                                         attr_channels=((1), (1)), voxel_size=voxel, block_resolution=16, block_count=50_000, device=device)
    intrinsic = o3d.core.Tensor(K.astype(np.float64))
    start = time.perf_counter()
    for i in range(len(depth)):
        extrinsic = np.eye(4)
        extrinsic[:3, :] = cam_from_world[i]
        extrinsic = o3d.core.Tensor(extrinsic)
        image = o3d.t.geometry.Image(o3d.core.Tensor(np.ascontiguousarray(depth[i], np.float32))).to(device)
        blocks = grid.compute_unique_block_coordinates(image, intrinsic, extrinsic, 1.0, max_depth, trunc / voxel)
        grid.integrate(blocks, image, intrinsic, extrinsic, 1.0, max_depth, trunc / voxel)
    seconds = time.perf_counter() - start
    surface = grid.extract_point_cloud(weight_threshold=float(data["weight_threshold"])).point.positions.numpy()
    coords, index = grid.voxel_coordinates_and_flattened_indices()
    weight = grid.attribute("weight").reshape((-1,))[index].numpy()
    voxels = coords.numpy()[weight > 0] + 0.5 * voxel  # voxel_coordinates are the voxels' corners
    np.savez(argv[1], surface=surface, voxels=voxels, seconds=seconds, version=o3d.__version__)
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
