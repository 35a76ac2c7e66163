"""Configuration of the reconstruction pipeline: one frozen dataclass per stage.

Load with ``teacher_drake.config.load_yaml(ReconstructConfig, path)``; unknown keys
are errors. Units are SI (metres, seconds) unless a field says otherwise.
"""

from __future__ import annotations

from dataclasses import dataclass, field


@dataclass(frozen=True)
class FramesConfig:
    """Frame extraction from the video."""

    mode: str = "stride"
    """'stride': ``num_frames`` frames evenly spread over the video; 'motion': a frame each time the view has moved
    ``min_flow`` since the last kept one (reconstruct.frames.motion_keyframes), at most ``num_frames``."""
    num_frames: int = 120
    """Frames kept, evenly spread over the video (fewer if the video is shorter); in 'motion' mode, the cap."""
    min_flow: float = 0.05
    """'motion': median displacement of the points tracked since the last kept frame that keeps the next one, as a
    fraction of the image's longest side (0.05: 32 px at 640 px, 3.5 deg of turn at a 50 deg vertical field of view)."""
    min_tracked_share: float = 0.6
    """'motion': a frame is also kept once fewer than this share of the points found on the last kept frame are still
    tracked (walking forward pushes them out of the view while the median displacement stays small)."""
    track_size_px: int = 320
    """'motion': longest side of the grey copy the points are tracked on, px."""
    max_size_px: int = 640
    """Longest image side after downscaling, px."""
    min_sharpness_ratio: float = 0.4
    """Frames whose variance of Laplacian is below this fraction of the video's median are dropped (blurred)."""
    min_frames: int = 10
    """Fewer usable frames than this is an error (the video is too short or too blurred)."""


@dataclass(frozen=True)
class SfmConfig:
    """pycolmap structure from motion (CPU).

    Everything is pycolmap's default except the SIFT features (4096 per frame from
    first octave 0 instead of 8192 from octave -1): on the test family
    (benchmarks/reconstruct_family.py) they give the same registration and accuracy
    in a fraction of the time. Options that did not win there went: all-pairs
    keyframe matching (its long-range pairs tie repeated textures far apart in the
    video together) and a sequential overlap of 6 instead of 10.
    """

    camera_model: str = "SIMPLE_RADIAL"
    """COLMAP camera model shared by all frames (one phone, one zoom)."""
    max_num_features: int = 4096
    """SIFT features per frame (pycolmap: 8192)."""
    first_octave: int = 0
    """SIFT first octave: -1 upsamples the image 2x first (pycolmap's default, ~4x slower); 0 suits ~640 px frames."""
    overlap: int = 10
    """Sequential matching: each frame is matched to this many following frames (pycolmap's default)."""
    quadratic_overlap: bool = True
    """Sequential matching also pairs each frame with the frames 2^k after it (pycolmap's default)."""
    chain_max_deg: float = 0.0
    """Long-range pairs (not consecutive in the kept sequence) whose relative rotation differs from the rotation chained
    through the consecutive pairs between them by more than this (plus ``chain_per_step_deg`` per link beyond the
    first) are deleted before mapping (reconstruct.pairs), deg; 0: no check."""
    chain_per_step_deg: float = 0.5
    """Allowance for the chain's own error, deg per consecutive pair it goes through beyond the first."""
    calibrate_focal: bool = True
    """After matching, estimate the focal length from the fundamental matrices of the verified pairs at most
    ``overlap`` frames apart (``pycolmap.calibrate_view_graph``, GLOMAP's view-graph calibration) and give it to the
    mapper as the camera's prior, instead of COLMAP's guess (1.2 x the longest side: 768 px at 640 px, where the
    family's true focal is 515 px). On by default since 2026-12-25 with ``loop_check_px`` and
    ``refine_focal_per_frame`` (issue 40: 9 of 12 phone-like rooms right against 2 without them, and none of today's
    family's right rooms broken; docs/reconstruct.md)."""
    focal_from_rotation: bool = False
    """After matching (and after ``calibrate_focal``): where the view graph gave no focal length (``calibrate_focal``
    off, failed, or left within ``rotation_focal_keep`` of COLMAP's guess, as on repeating textures), the focal from
    the homographies of the verified window pairs that turn (reconstruct.focal) becomes the camera's prior, when at
    least ``rotation_focal_min_pairs`` pairs give it."""
    rotation_focal_min_pairs: int = 8
    """Window pairs that must constrain the focal for ``focal_from_rotation`` to use it."""
    rotation_focal_keep: float = 0.02
    """A view-graph focal within this (relative) of COLMAP's guess counts as no calibration."""
    mapper: str = "incremental"
    """'incremental': ``pycolmap.incremental_mapping`` (registers frame after frame by PnP against the map);
    'global': ``pycolmap.global_mapping`` (GLOMAP: rotation averaging, then global positioning)."""
    ba_global_ratio: float = 1.1
    """Incremental mapper: the model is bundle-adjusted as a whole each time its registered frames or points have grown
    by this factor since the last time (pycolmap's ``ba_global_frames_ratio`` and ``ba_global_points_ratio``, whose
    default this is); between, only the new frame's neighbourhood is, and the whole model is refined at the end either
    way. 1.3 maps a 60 s phone video's 240 frames in 53 s against 72 s at 1.1 to the same camera error, but it
    fragments the window pairs' model of turns on the spot: phone room 11 (20 s) then folds (53 cm against 1.0 cm;
    docs/reconstruct.md, issue 40)."""
    loop_check_px: float = 4.0
    """Long-range pairs (more than ``overlap`` frames apart in the kept sequence) are checked against a first model
    mapped from the window pairs alone: a pair with under ``loop_check_min_share`` of its inlier matches within this
    Sampson distance of the epipolar geometry that model gives its two frames (with that model's refined camera) is
    deleted before the final mapping (reconstruct.pairs.agreeing_share), px; 0: no check."""
    loop_check_min_share: float = 0.8
    """Share of a long-range pair's inliers that must agree with the first model's poses for the pair to stay."""
    refine_focal_per_frame: bool = True
    """After mapping, one camera per registered frame, each with its own focal length, bundle-adjusted from the shared
    camera (reconstruct.sfm): a phone's focal length breathes, and one focal for all puts each frame's centre off
    along its optical axis by about its depth times its focal error."""
    focal_per_frame_max_change: float = 0.05
    """Keep the shared camera when a frame's own focal length moves further than this from it (relative)."""
    min_model_frames_ratio: float = 0.5
    """The largest model must register at least this fraction of the frames."""
    num_threads: int = -1
    """Threads for extraction (processes, when ``repeatable``), matching and mapping; -1: all cores."""
    seed: int = 0
    """pycolmap random seed: every ``random_seed`` in pycolmap's options (RANSAC of the two-view verification, the
    mapper, the triangulation, the view-graph calibration; reconstruct.sfm.seed_options)."""
    repeatable: bool = True
    """Extract the SIFT features on one thread per process (contiguous parts of the video, one process each, appended in
    order: reconstruct.features) and match and verify the pairs on one thread, so that COLMAP numbers the images in
    the video's order and verifies every pair with the same random draws in every run; with ``seed``, the same frames
    then give the same model (to 1e-9 of the model's units: the multithreaded bundle adjustment sums in a varying
    order). On more extraction threads the numbering follows the order the threads finish in, and the mapping, which
    goes by the numbers, differs from run to run (docs/reconstruct.md, issue 40). On more matching threads a pair is
    verified by whichever thread is free, and COLMAP's random generator is per thread: in one clean-clone CI run on a
    fully loaded machine two runs of the same 16 frames verified 4 of 39 pairs with other inlier counts (199 against
    999). Not reproduced on demand (6 runs on each thread count under lighter load were identical); one thread takes
    the scheduling out of the verification. Matching is the cheap stage (1.5 s of 13 s on 16 frames)."""


@dataclass(frozen=True)
class ScaleConfig:
    """Gravity (floor plane) and metric scale."""

    aruco_size_m: float = 0.0
    """Printed side length of the ArUco marker's black square, m; 0: no marker."""
    aruco_dict: str = "DICT_4X4_50"
    """OpenCV predefined dictionary of the marker (cv2.aruco.<name>)."""
    known_distance: str = ""
    """'FRAME:X1,Y1,X2,Y2,METRES': two pixels of decoded video frame FRAME and their distance, m."""
    camera_height_m: float = 1.4
    """Prior height of the phone above the floor, m (used only when nothing better is given)."""
    floor_inlier_rel: float = 0.005
    """Floor RANSAC inlier distance as a fraction of the median camera-to-point distance (scale-free)."""
    ransac_iterations: int = 2000
    seed: int = 0


@dataclass(frozen=True)
class DenseConfig:
    """Dense depth per registered frame by a plane sweep over posed neighbours (reconstruct.dense)."""

    max_size_px: int = 320
    """Depth images are downscaled to this width, px (a 5 cm voxel at 3 m is ~4 px at 320 px and 50 deg)."""
    max_frames: int = 120
    """Depth maps for at most this many registered frames, evenly spread over the video's order (the rest of a longer
    video's frames are not swept and not used as neighbours); 0: every registered frame. A 60 s phone video keeps 240
    frames, and at 0.5 m/s every other one is 12 cm from the next: the sweep's cost halves while the neighbours it finds
    stay as close as a 30 s video's (issue 40's 5-minute budget)."""
    processes: int = 0
    """Processes the frames are swept on (one OpenCV thread each); 0: one per core. The depth maps do not depend on it."""
    num_neighbours: int = 4
    """Neighbours matched per frame."""
    best_of: int = 2
    """Per pixel, the mean of this many best neighbour scores is the matching score (the rest may be occluded)."""
    min_baseline_m: float = 0.08
    """Neighbours closer than this to the frame give too little parallax, m."""
    good_baseline_m: float = 0.5
    """Neighbours are ranked by shared points times min(1, baseline / this), m."""
    max_view_angle_deg: float = 35.0
    """Neighbours looking further away from the frame's direction overlap too little, deg."""
    num_planes: int = 64
    """Depth planes, uniform in inverse depth over the frame's range."""
    near_planes: int = 64
    """Planes of the near sweep, from ``min_depth_m`` to where the frame's range starts (0: no near sweep). A surface
    nearer than the frame's sparse points (the upper part of a tall obstacle passed at arm's length, which SfM found
    no features on) lies outside that range: the main sweep can only give it a wrong, farther depth."""
    near_neighbours: int = 4
    """Neighbours of the near sweep: the nearest candidates by baseline (a near surface leaves the view of the wide
    baselines the main sweep prefers, or looks too different there)."""
    min_depth_m: float = 0.3
    max_depth_m: float = 15.0
    """Bounds of the swept range (each frame's own range comes from its sparse points), m."""
    window_px: int = 7
    """ZNCC window side, px (at the dense resolution)."""
    min_score: float = 0.6
    """Lowest matching score (ZNCC) of a kept depth."""
    min_texture: float = 0.01
    """Lowest grey-level standard deviation in the window of a kept depth (grey in 0-1)."""
    min_peak_margin: float = 0.05
    """The best score must beat the best one off its own peak (+-2 planes) by this much (repetitive texture)."""
    consistency_rel: float = 0.03
    """A neighbour confirms a depth when its own depth there agrees within this fraction."""
    min_consistent: int = 1
    """Neighbours that must confirm a depth."""


@dataclass(frozen=True)
class FusionConfig:
    """Fusion of the depth maps into a 3-state voxel grid: occupied / free / unknown (reconstruct.fusion)."""

    voxel_m: float = 0.05
    """Voxel edge, m."""
    max_height_m: float = 3.0
    """Top of the grid, m (the floor is z = 0)."""
    ray_stride_px: int = 2
    """Free space is carved along every this-th pixel's ray (in both directions); every pixel adds a hit."""
    carve_margin_m: float = 0.1
    carve_margin_rel: float = 0.03
    """A ray carves free space up to this much short of its depth (plus this fraction of it): depth noise
    would otherwise carve the surface it hit, m / fraction."""
    max_range_m: float = 5.0
    """Depth points farther than this from their camera are far hits: they count for walls (often seen only from
    across the room) but not for obstacles (a 3 % depth error is 15 cm there); their rays carve free space all the same, m."""
    min_hits: int = 5
    """Hits a voxel needs to be occupied."""
    hit_weight: float = 1.0
    free_weight: float = 2.0
    """A voxel with hits is occupied when hits * hit_weight exceeds passes * free_weight (a log-odds vote, as in OctoMap)."""


@dataclass(frozen=True)
class ObstaclesConfig:
    """Obstacle footprints and free space from the metric, gravity-aligned points."""

    min_height_m: float = 0.10
    """Points lower than this above the floor are floor, m. Below ~10 cm, features where an
    obstacle meets the floor triangulate badly and would widen footprints by several cm."""
    max_height_m: float = 2.0
    """Points higher than this are ceiling or wall tops and are ignored for footprints, m."""
    min_track_length: int = 3
    """Points seen in fewer frames are ignored for walls and obstacles (unreliable depth)."""
    max_point_error_px: float = 1.5
    """Points with a larger mean reprojection error are ignored for walls and obstacles, px."""
    outlier_neighbours: int = 4
    outlier_distance_ratio: float = 2.0
    """A point whose distance to its outlier_neighbours-th nearest neighbour exceeds this multiple
    of the median such distance is a stray triangulation, ignored (density-relative)."""
    cell_m: float = 0.05
    """Occupancy grid cell, m."""
    min_points_per_cell: int = 1
    """A cell with fewer points is empty."""
    min_area_m2: float = 0.02
    """Footprints smaller than this are noise, m^2."""
    min_cluster_points: int = 5
    """An occupied blob with fewer points is noise, not an obstacle."""
    ray_stop_m: float = 0.15
    """Free-space carving leaves out the last this much of each camera-to-point ray, m (the point's depth noise
    would otherwise carve the surface it lies on)."""
    max_view_gap_deg: float = 180.0
    """A blob whose points' viewing directions leave a larger gap was seen from one side: its unseen back is
    completed into the space no viewing ray carved (reconstruct.obstacles.completion.complete_unseen), deg."""
    carve_height_quantile: float = 0.75
    """Free space carved below this quantile of a one-sided blob's point heights bounds its unseen back: a little
    under its top, so that a stray high point does not make the rays that graze the top look like free space."""
    wall_inlier_m: float = 0.03
    """Vertical-plane RANSAC inlier distance for walls, m."""
    wall_min_points: int = 150
    """A vertical plane with fewer inliers is not a wall."""
    wall_min_length_m: float = 1.5
    """A vertical plane spanning less than this is an obstacle side, not a wall, m."""
    explained_within_m: float = 0.1
    """An obstacle point farther than this from every footprint is unexplained (reconstruct.obstacles.measures.coverage), m."""
    wall_clearance_m: float = 0.15
    """Points closer than this to a wall (in front of it) are wall, not obstacle, m: far walls triangulate
    with several cm of depth noise, more than ``wall_inlier_m``."""
    max_walls: int = 6
    seed: int = 0
    source: str = "dense"
    """'dense': walls and footprints from the fused voxel grid (occupied / free / unknown; reconstruct.fusion);
    'sparse': from the SfM points (the pipeline before issue 26; no dense stage is run)."""
    dense_wall_inlier_m: float = 0.04
    """Wall plane inlier distance on the fused surface points (denser and flatter than the sparse ones), m."""
    dense_wall_clearance_m: float = 0.15
    """Fused surface within this in front of a wall is wall, m."""
    dense_min_height_m: float = 0.12
    """Occupied voxels whose surface point is lower than this are floor, m."""
    min_obstacle_voxels: int = 12
    """A connected set of occupied voxels with fewer voxels is noise."""
    dense_min_column_voxels: int = 2
    """An obstacle's surface point is kept for its footprint only when its voxel column (a 5 cm x-y cell of the voxel
    grid) holds at least this many of the obstacle's occupied voxels, or when it lies in the obstacle's top two voxel
    layers (reconstruct.obstacles.dense_geometry.column_supported): a side face stacks voxels in every column it crosses and a top seen
    from above is one voxel thick, while a stray hit at a face's foot sits alone in its column and pulls the hull out
    (7-12 cm on the circling room's box). 1 keeps every point."""
    dense_side_percentile: float = 85.0
    """A dense footprint's outline goes to this percentile of the offsets of its face points from the hull
    (reconstruct.obstacles.faces.fit_to_faces; a box side by side): the hull lies on the outermost of them, 5-9 cm outside
    the faces with the fused depth's spread; the median would be the face itself, the 85th percentile stays a little
    outside it (chosen over the 75th on the test family, benchmarks/reconstruct_family.py: graded IoU 0.72 for both,
    the least-covered true footprints 49 % instead of 46 % covered)."""
    dense_min_split_m: float = 0.8
    """A dense obstacle's cells are cut into convex parts (an L-shaped desk) only when they span at least this much, m:
    on 5 cm cells a noisy 0.4 m column's solidity falls below the cut's threshold and one column became two
    footprints (the tall_thin room)."""
    dense_side_band_m: float = 0.15
    """Face points within this distance of a box's side (outside, and inside up to a quarter of its depth) are its, m."""
    dense_side_min_points: int = 20
    """A box side with fewer face points near it (an inferred back) keeps the hull's side."""
    view_max_distance_m: float = 6.0
    """Farthest camera counted in an obstacle's ``frames_in_view`` (reconstruct.obstacles.measures.frames_in_view), m."""
    max_fill_m: float = 0.6
    """Unknown space behind an observed surface (swept away from its cameras) joins the obstacle up to this deep, m;
    the sweep stops sooner at the first cell seen free below the obstacle's top (a ray crossed it in a voxel layer
    wholly below the top). Marked ``back_inferred``."""
    dense_box_max_free_share: float = 0.05
    """A dense footprint that its hull does not make a box is a box when the side-face points lie at least as close
    to that box's outline as to the hull's, and at most this share of the box's cells lie outside the hull where rays
    crossed below the obstacle's top (reconstruct.obstacles.faces.choose_box): a box seen at one corner, its far corner
    unseen."""
    enclosing_width_m: float = 0.25
    """Seen faces whose points span at least this in every direction (minimum-area rectangle) enclose the obstacle:
    the fill behind them stays within their convex hull; a narrower set (one face) is filled up to max_fill_m, m."""
    disc_max_rms_m: float = 0.015
    """An obstacle's side surface within this (rms) of a vertical cylinder is a drum: its footprint is the disc
    (reconstruct.obstacles.footprints.arc_disc), m."""
    min_disc_span_deg_seen: float = 270.0
    """A disc whose seen arc is shorter than this is marked ``back_inferred`` (its back came from the shape), deg."""
    wall_height_min_m: float = 2.0
    """A wall whose top was not seen (the phone tilted down) is exported at least this tall, m (``top_seen`` false)."""


@dataclass(frozen=True)
class TextureConfig:
    """Per-face textures projected from the frames."""

    px_per_m: float = 200.0
    """Texture resolution on the surface, px per m."""
    floor_px_per_m: float = 50.0
    """Floor texture resolution, px per m (the floor is large: its texels cost the most)."""
    max_face_px: int = 256
    """Longest side of one face's texture, px."""
    max_views: int = 8
    """Frames blended per face (the most frontal ones)."""


@dataclass(frozen=True)
class QualityConfig:
    """Quality gates: a twin failing any of them is refused (exit 1) unless ``accept_low_quality``."""

    accept_low_quality: bool = False
    """Write the twin even when a check fails (the report's ``quality`` section still says which)."""
    min_registered_fraction: float = 0.95
    """Registered frames over kept frames (the frames that did not register are lost views)."""
    min_camera_height_m: float = 0.0
    """Lowest camera above the floor, m: a camera under the floor means a wrong floor or a broken model."""
    max_camera_height_spread: float = 0.5
    """(highest - lowest camera height) / median height: a hand-held phone stays within a few tens of cm,
    a tilted floor plane or a bent model spreads the heights along the walk."""
    max_focal_change: float = 0.5
    """|f / f0 - 1| for the fitted focal length f and SfM's initial guess f0 (COLMAP: 1.2 x the longest image side;
    phones film at 0.55-0.7 of that)."""
    min_floor_inliers: int = 200
    """Sparse points on the floor plane."""
    min_floor_inlier_fraction: float = 0.05
    """Floor points over all sparse points."""
    max_marker_inconsistency: float = 0.05
    """Spread of the marker's per-frame PnP scales, or their disagreement with the triangulated scale
    (reconstruct.quality.marker_inconsistency; fractions); checked when a marker size is given."""
    min_marker_frames: int = 3
    """Registered frames that must detect the marker when a marker size is given."""
    max_unexplained_obstacle_points: float = 0.03
    """Share of the points 10 cm - 2 m above the floor (not walls) that no footprint explains
    (reconstruct.obstacles.measures.coverage): an obstacle seen but dropped. 0.3-0.4 % on the built-in test room,
    2.1 % on family room 0 (every footprint right), 4-18 % on family rooms 2, 4 and 6 (each misses an obstacle)."""
    min_observed_boundary_share: float = 0.6
    """Share of the navigable boundary next to an observed surface (reconstruct.quality.observed_checks; dense footprints only)."""
    min_observed_obstacle_share: float = 0.5
    """Lowest observed share of an obstacle's perimeter (perimeter near a wall not counted; dense footprints only)."""
    max_inferred_area_share: float = 0.5
    """Largest share of an obstacle's footprint filled in behind its seen faces (reconstruct.quality.observed_checks;
    dense footprints only). On the family and its validation rooms every obstacle above it had footprint IoU 0.64 or
    less (a drum seen from one side in validation room 12: 72 % filled in, IoU 0.39, in a twin the other gates
    accepted); the obstacles of the twins accepted there (family room 0 and the circling room) had 5 % or less."""
    max_obstacle_tops_unseen: int = 0
    """Obstacles whose top was never in view (their height is only the highest part seen; dense footprints only)."""
    min_obstacle_frames: int = 10
    """Fewest registered frames an obstacle must be in view in, within ``ObstaclesConfig.view_max_distance_m``
    (reconstruct.quality.observed_checks; dense footprints only): fewer, and its footprint rests on a few distant views
    (the near_walls room: obstacles seen in 2-6 frames from across the room, footprint IoU 0.00-0.50). The benchmark
    grades an obstacle at the same count."""


@dataclass(frozen=True)
class ReconstructConfig:
    """The whole pipeline: video -> scene folder."""

    frames: FramesConfig = field(default_factory=FramesConfig)
    sfm: SfmConfig = field(default_factory=SfmConfig)
    scale: ScaleConfig = field(default_factory=ScaleConfig)
    dense: DenseConfig = field(default_factory=DenseConfig)
    fusion: FusionConfig = field(default_factory=FusionConfig)
    obstacles: ObstaclesConfig = field(default_factory=ObstaclesConfig)
    texture: TextureConfig = field(default_factory=TextureConfig)
    quality: QualityConfig = field(default_factory=QualityConfig)
    scene_name: str = "reconstructed"
