"""Augmentation throughput: teacher-relabelled samples per second (``dcbf augment``'s code path).

States come from a real collection (``--data DIR``, or a small one collected here), tiled to
``--states`` rows into a store whose frames are 1x1 (augmentation never reads frames), then
augmented with the default settings (K = 8: 7 candidates per state) and timed. Baseline in
the same run: the online path, ``Teacher.filter`` one (state, command) at a time, on a subset.
Prints JSON and a one-line summary with the projected time for the published 12 M samples
(target: under 10 minutes on 2 cores).

    python benchmarks/augment.py [--data DIR] [--states 200000] [--threads 2]
"""

from __future__ import annotations

import argparse
import json
import os
import tempfile
import time
from pathlib import Path

import numpy as np

PUBLISHED_SAMPLES = 12_000_000


def source_dataset(tmp: Path, data: str | None) -> Path:
    if data is not None:
        return Path(data)
    from teacher_drake.dataset.collect import CollectConfig, collect
    from teacher_drake.world.simulation import WorldConfig

    out = tmp / "source"
    collect(CollectConfig(scene="lobby", nominals=("expert", "forward"), episodes=2, seed=901, world=WorldConfig(time_limit_s=20.0)), out, quiet=True)
    return out


def tiled_store(source: Path, out: Path, states: int) -> Path:
    """A store with ``states`` rows: the source's episodes repeated, frames replaced by 1x1 black."""
    from teacher_drake.dataset.store import DatasetWriter, EpisodeData, open_dataset, step_schema

    ds = open_dataset(source)
    meta = {k: v for k, v in ds.meta.items() if k not in ("schema_version", "config_hash")}
    meta = {**meta, "image_height": 1, "image_width": 1, "config": {**meta["config"], "benchmark_tiled_from": str(source)}}
    names = [n for n in step_schema(1, 1, int(meta["n_rays"]), version=ds.schema_version) if n != "frames"]
    episodes = []
    for ep in ds.episodes:
        rows = slice(ep["start"], ep["stop"])
        steps = {n: ds.read(n, rows) for n in names}
        steps["history"] = steps["history"] - ep["start"]
        steps["frames"] = np.zeros((ep["stop"] - ep["start"], 1, 1, 3), np.uint8)
        steps.setdefault("human_box", np.full((ep["stop"] - ep["start"], 1, 4), np.nan, np.float32))  # a version-1 source has none
        episodes.append(EpisodeData(steps, 0, 0, ep["trial_seed"], ep["trial_index"], 0))
    written = 0
    with DatasetWriter.open(out, meta) as writer:
        while written < states:
            for ep in episodes:
                writer.append_episode(ep)
                written += ep.n_steps
                if written >= states:
                    break
    return out


def online_baseline(folder: Path, n: int) -> dict[str, float]:
    """``Teacher.filter`` per (state, candidate) on ``n`` augmented samples."""
    from teacher_drake.dataset.store import open_dataset
    from teacher_drake.observation import PrivilegedObservation
    from teacher_drake.cbf.teacher import Teacher, recorded_teacher_config

    ds = open_dataset(folder)
    teacher = Teacher(recorded_teacher_config(ds.meta["config"]["teacher"]))
    picks = np.arange(n)
    state, u = ds.read_augmented("state", picks), ds.read_augmented("u", picks).astype(np.float64)
    batch = ds.privileged(state)
    observations = [
        PrivilegedObservation(batch.x[i], batch.ray_bearings[i], batch.ray_ranges[i], batch.human_track[i], batch.human_visible[i],
                              float(batch.human_radius[i]), float(batch.stride_s[i]), batch.history_age_s[i])
        for i in range(n)
    ]
    started = time.perf_counter()
    for obs, cand in zip(observations, u, strict=True):
        teacher.filter(obs, cand)
    elapsed = time.perf_counter() - started
    return {"samples": n, "time_s": elapsed, "samples_per_s": n / elapsed}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--data", default=None, help="a collected dataset to take states from (default: collect a small one)")
    parser.add_argument("--states", type=int, default=200_000)
    parser.add_argument("--threads", type=int, default=2, help="OpenMP threads of the compiled barrier terms")
    parser.add_argument("--baseline-samples", type=int, default=2000)
    args = parser.parse_args()
    os.environ["OMP_NUM_THREADS"] = str(args.threads)
    from teacher_drake.dataset.augment import AugmentConfig, augment

    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        folder = tiled_store(source_dataset(tmp, args.data), tmp / "tiled", args.states)
        augment(tmp / "tiled", AugmentConfig(per_state=2))  # warm-up: compiled code, caches (then replaced)
        started = time.perf_counter()
        report = augment(folder, AugmentConfig())
        elapsed = time.perf_counter() - started
        baseline = online_baseline(folder, args.baseline_samples)
    rate = report.new_samples / elapsed
    summary = {
        "states": report.states, "samples": report.new_samples, "feasible": report.feasible, "time_s": elapsed, "samples_per_s": rate,
        "baseline_online_filter": baseline, "speedup_vs_online": rate / baseline["samples_per_s"],
        "projected_minutes_12M": PUBLISHED_SAMPLES / rate / 60, "target_minutes_12M": 10.0,
        "threads": args.threads, "cpu_count": os.cpu_count(), "load_average": os.getloadavg(),
    }
    print(json.dumps(summary, indent=2))
    print(
        f"augment: {rate:.3g} samples/s ({report.new_samples} samples of {report.states} states in {elapsed:.1f} s), "
        f"online Teacher.filter {baseline['samples_per_s']:.3g}/s (x{summary['speedup_vs_online']:.0f}); "
        f"12 M samples: {summary['projected_minutes_12M']:.1f} min (target 10)"
    )


if __name__ == "__main__":
    main()
