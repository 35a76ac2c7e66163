"""Quality gates of a reconstruction: each check's value, threshold and verdict, with the cause and a remedy.

Pure functions of the SfM summary (``sfm.json``), the align stage's
measurements (``align.json``) and the obstacles stage's coverage (``geometry.json``). :func:`enforce` raises
:class:`~reconstruct.errors.LowQualityError` naming every failed check unless
the user accepts a low-quality twin.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

from reconstruct.config import QualityConfig
from reconstruct.errors import LowQualityError

DEFAULT_FOCAL_FACTOR = 1.2
"""COLMAP's initial focal guess without EXIF: this times the longest image side, px."""


@dataclass(frozen=True)
class Check:
    """One quality check: ``value`` compared with ``threshold`` (``comparison`` is '>=' or '<=' for a pass)."""

    name: str
    value: float
    threshold: float
    comparison: str
    passed: bool
    cause: str
    """What a failure means, with the numbers."""
    remedy: str


def _check(name: str, value: float, threshold: float, comparison: str, cause: str, remedy: str) -> Check:
    passed = bool(value >= threshold) if comparison == ">=" else bool(value <= threshold)
    return Check(name, float(value), float(threshold), comparison, passed, cause, remedy)


def marker_inconsistency(marker: dict, scale: dict) -> float:
    """How far the marker disagrees with the model, as a fraction (see align.MarkerEvidence for the fields).

    With 3+ per-frame PnP scales: their robust spread, or their median's
    disagreement with the triangulated scale when that set the scale, whichever
    is larger. A wrong model (or wrong poses) scatters the per-frame scales by
    tens of percent; a right one keeps them within ~1 %. The triangulated
    square's distortion is not part of it: on short baselines (a turn on the
    spot) triangulation is noisy where the model is right. Without PnP scales,
    the distortion itself (inf when the corners do not triangulate).
    """
    if marker.get("pnp_spread") is not None:
        parts = [marker["pnp_spread"]]
        if scale.get("detail", "").startswith("triangulated") and marker.get("pnp_metres_per_unit_median"):
            parts.append(abs(marker["pnp_metres_per_unit_median"] / scale["metres_per_unit"] - 1.0))
        return float(max(parts))
    return float("inf") if marker.get("distortion") is None else float(marker["distortion"])


def checks(conf: QualityConfig, sfm_info: dict, align_info: dict, marker_requested: bool, coverage: dict | None = None, geometry: dict | None = None) -> list[Check]:
    """All quality checks of one reconstruction (see QualityConfig for each threshold).

    ``coverage``: the obstacles stage's ``coverage`` (geometry.json, reconstruct.obstacles.measures.coverage); when given,
    the missed-obstacle check is added. ``geometry``: the whole geometry.json; when it has an ``observed`` record
    (footprints from dense depth), the observed-share checks are added (:func:`observed_checks`).
    """
    kept, registered = sfm_info["frames_total"], sfm_info["frames_registered"]
    camera = sfm_info["camera"]
    focal = float(camera["params"][0])
    focal_guess = float(sfm_info.get("initial_focal_px") or DEFAULT_FOCAL_FACTOR * max(camera["width"], camera["height"]))
    height = align_info["camera_height_m"]
    floor = align_info["floor"]
    result = [
        _check("registered_fraction", registered / kept, conf.min_registered_fraction, ">=",
               f"structure from motion registered {registered} of {kept} kept frames",
               "film one continuous, slow pass with overlapping views; avoid fast turns and blank walls"),
        _check("min_camera_height_m", height["min"], conf.min_camera_height_m, ">=",
               f"the lowest camera is {height['min']:.2f} m above the fitted floor (below it when negative): the floor plane or the model is wrong",
               "keep more floor in view (tilt the phone down), walk over textured floor, and film slowly so the model holds together"),
        _check("camera_height_spread", (height["max"] - height["min"]) / max(abs(height["median"]), 1e-9), conf.max_camera_height_spread, "<=",
               f"camera heights range {height['min']:.2f}..{height['max']:.2f} m around a median of {height['median']:.2f} m: "
               "a hand-held phone stays level, so the floor plane is tilted or the model bends",
               "hold the phone at a steady height, keep the floor in view, and film slowly (more overlap between frames)"),
        _check("focal_change", abs(focal / focal_guess - 1.0), conf.max_focal_change, "<=",
               f"the fitted focal length {focal:.0f} px is far from the initial guess {focal_guess:.0f} px: self-calibration failed",
               "film with translation (walk, do not only turn), keep the zoom fixed, and film textured surfaces at several depths"),
        _check("floor_inliers", floor["inliers"], conf.min_floor_inliers, ">=",
               f"only {floor['inliers']} sparse points lie on the fitted floor plane",
               "keep more floor in view (tilt the phone down ~20 deg); a plain floor needs a rug, tape or newspaper on it"),
        _check("floor_inlier_fraction", floor["inliers"] / max(floor.get("points", floor["inliers"]), 1), conf.min_floor_inlier_fraction, ">=",
               f"{floor['inliers']} of {floor.get('points', floor['inliers'])} sparse points lie on the fitted floor plane",
               "keep more floor in view (tilt the phone down ~20 deg); a plain floor needs a rug, tape or newspaper on it"),
    ]
    if marker_requested:
        marker = align_info.get("marker") or {"frames_seen": 0}
        seen = marker["frames_seen"]
        result.append(_check("marker_frames", seen, conf.min_marker_frames, ">=",
                             f"the marker was detected in {seen} registered frames: the scale falls back to {align_info['scale']['source']}",
                             "film the marker from 3+ places, large and sharp in the frame (or check --aruco-dict); without a marker, drop --aruco-size"))
        if seen >= conf.min_marker_frames:
            result.append(_check("marker_inconsistency", marker_inconsistency(marker, align_info["scale"]), conf.max_marker_inconsistency, "<=",
                                 f"the marker seen in {seen} frames is inconsistent with the model (corner distortion {_pct(marker['distortion']) if marker['distortion'] is not None else ': the corners do not triangulate'}, "
                                 f"per-frame PnP scale spread {_pct(marker['pnp_spread'])}): the model is distorted or the marker is not flat",
                                 "film slowly with the marker and its surroundings in view from several places; print the marker flat on stiff card"))
    if coverage is not None:
        result.append(unexplained_check(conf, coverage))
    if geometry is not None and geometry.get("observed") is not None:
        result += observed_checks(conf, geometry)
    return result


def observed_checks(conf: QualityConfig, geometry: dict) -> list[Check]:
    """How much of what bounds the free space was seen rather than inferred (geometry.json from dense depth).

    ``observed_boundary_share``: of the navigable region's boundary, the share next to an observed surface (a wall or
    an obstacle) rather than to space nobody looked at. ``observed_obstacle_surface``: the lowest observed perimeter
    share of an obstacle (perimeter within 0.35 m of a wall is not counted); the message names that obstacle, where it
    is and how big, so the remedy can say which one to walk around. ``obstacle_frames_in_view``: the fewest registered
    frames an obstacle is in view in (within 6 m): a footprint measured from a few distant views is a guess even where
    its perimeter counts as observed. ``obstacle_inferred_area``: the largest share of an obstacle's footprint that was
    filled in behind its seen faces rather than seen or enclosed by them. ``obstacle_tops_unseen``: obstacles whose top was never in view (their height is a
    lower bound).
    """
    observed = geometry["observed"]
    share = float(observed["boundary_share"])
    result = [_check("observed_boundary_share", share, conf.min_observed_boundary_share, ">=",
                     f"only {100 * share:.0f} % of the navigable boundary lies next to a surface the cameras saw; the rest borders space nobody "
                     "looked at, so the twin's free space may end where the room does not (or run on where it does)",
                     "film the whole room: turn to face every wall with the floor at its foot in view, and the corners")]
    obstacles = [(k, ob) for k, ob in enumerate(geometry["obstacles"]) if ob.get("observed_share") is not None]
    if obstacles:
        k, worst = min(obstacles, key=lambda item: item[1]["observed_share"])
        where = _where(k, worst)
        inferred = "; its back was inferred" if worst.get("back_inferred") else ""
        result.append(_check("observed_obstacle_surface", worst["observed_share"], conf.min_observed_obstacle_share, ">=",
                             f"{where}: only {100 * worst['observed_share']:.0f} % of its perimeter was seen{inferred}, so its footprint is partly a guess",
                             f"walk around {where.split(' (')[0]} (see map.png), or past it on two sides, keeping it in view from 1-3 m"))
        sized = [(k, ob, _inferred_share(ob)) for k, ob in obstacles if ob.get("inferred_area_m2") is not None]
        if sized:
            k, most, share_inferred = max(sized, key=lambda item: item[2])
            where = _where(k, most)
            result.append(_check("obstacle_inferred_area", share_inferred, conf.max_inferred_area_share, "<=",
                                 f"{where}: {100 * share_inferred:.0f} % of its footprint ({most['inferred_area_m2']:.2f} m^2) lies behind "
                                 "the faces that were seen and was filled in, so the footprint is mostly a guess",
                                 f"walk around {where.split(' (')[0]} (see map.png), or past it on two sides, keeping it in view from 1-3 m"))
        viewed = [(k, ob) for k, ob in obstacles if ob.get("frames_in_view") is not None]
        if viewed:
            k, fewest = min(viewed, key=lambda item: item[1]["frames_in_view"])
            n = fewest["frames_in_view"]
            result.append(_check("obstacle_frames_in_view", n, conf.min_obstacle_frames, ">=",
                                 f"{_where(k, fewest)} was in view in only {n} frames: its footprint rests on a few views, often from afar",
                                 f"walk past obstacle_{k} (see map.png) within 1-3 m, keeping it in view for a few seconds"))
        unseen = [k for k, ob in obstacles if ob.get("top_seen") is False]
        names = ", ".join(f"obstacle_{k} (seen up to {geometry['obstacles'][k]['height']:.2f} m)" for k in unseen)
        result.append(_check("obstacle_tops_unseen", len(unseen), conf.max_obstacle_tops_unseen, "<=",
                             f"the top of {names} was never in view: its height is only the highest part seen",
                             "film tall obstacles from 2-3 m away with the phone level, so their tops are in the frame"))
    return result


def _inferred_share(obstacle: dict) -> float:
    """Share of a dense obstacle's footprint cells filled in behind its seen faces (of seen, enclosed and filled)."""
    inferred = float(obstacle["inferred_area_m2"])
    total = inferred + float(obstacle.get("observed_area_m2", 0.0)) + float(obstacle.get("enclosed_area_m2", 0.0))
    return inferred / total if total > 0 else 0.0


def _where(k: int, obstacle: dict) -> str:
    """'obstacle_K (W x D m, H m tall, at x X, y Y m)' for a geometry.json obstacle record."""
    fp = [tuple(p) for p in obstacle["footprint"]]
    xs, ys = [p[0] for p in fp], [p[1] for p in fp]
    return f"obstacle_{k} ({max(xs) - min(xs):.2f} x {max(ys) - min(ys):.2f} m, {obstacle['height']:.2f} m tall, at x {sum(xs) / len(xs):.1f}, y {sum(ys) / len(ys):.1f} m)"


def unexplained_check(conf: QualityConfig, coverage: dict) -> Check:
    """Share of the above-floor obstacle points that no footprint explains: an obstacle seen but not reconstructed."""
    total, missed = coverage["obstacle_points"], coverage["unexplained_points"]
    return _check("unexplained_obstacle_points", missed / max(total, 1), conf.max_unexplained_obstacle_points, "<=",
                  f"{missed} of {total} points 10 cm - 2 m above the floor lie on no obstacle footprint: an obstacle was seen "
                  "(too few points or from too far) but not reconstructed, so the twin's free space may run through it",
                  "film every obstacle from 1-3 m, walking round it or past it on two sides; keep it in view for several steps")


def _pct(value: float | None) -> str:
    return "n/a" if value is None else f"{100 * value:.1f} %"


def section(all_checks: list[Check], accepted: bool) -> dict:
    """The report's ``quality`` section."""
    return {
        "passed": all(c.passed for c in all_checks),
        "accepted_low_quality": accepted,
        "checks": [{k: v for k, v in asdict(c).items() if k not in ("cause", "remedy")} | ({} if c.passed else {"cause": c.cause, "remedy": c.remedy}) for c in all_checks],
    }


def enforce(all_checks: list[Check], accept_low_quality: bool) -> None:
    """Raise LowQualityError naming every failed check with its cause and remedy, unless ``accept_low_quality``."""
    failed = [c for c in all_checks if not c.passed]
    if failed and not accept_low_quality:
        lines = [f"- {c.name} = {c.value:.3g} (needs {c.comparison} {c.threshold:.3g}): {c.cause}. Remedy: {c.remedy}." for c in failed]
        raise LowQualityError(
            f"the twin failed {len(failed)} quality check(s):\n" + "\n".join(lines)
            + "\nRerun with --accept-low-quality to write it anyway (stages already done are reused)."
        )
