"""Write the throughput golden files from a named commit (the files are committed; each regeneration is a commit saying why).

    git -C /work/main worktree add /tmp/base COMMIT
    PYTHONPATH=/tmp/base python /tmp/base/tests/golden/make_throughput_golden.py tests/golden

The files in ``tests/golden`` were written at:

- dd8e449, the commit before the throughput work (issue 22): the fast paths had to give its answers;
- f630f11 (issue 37, one visibility rule for the teacher and the student's label: a body point inside the
  image and not occluded, in any of the three history frames). Against dd8e449's files, exactly these
  changed: ``human_visible`` (67 rows, episodes 0, 2, 3) and ``visible`` (66 rows, now "seen in any of the
  three frames"), the teacher's counterfactual label in the nominal rollouts of the expert and IL
  (``u_safe`` 15 rows, ``intervened`` 14), the new ``human_box``; in the evaluation, the interventions
  and closest distances of il and forward under the teacher (forward: 0 -> 2 interventions). Frames,
  executed commands, states, episode ends and every outcome stayed the same.
- c269750 (issue 36, ``TeacherConfig.static_clearance`` 0.015 -> 0.10 m). Against f630f11's files: the teacher
  rollouts moved (``x``, ``speed``, ``ray_ranges`` 85 of 358 rows, ``u_exec`` 88, ``u_nom`` 82, ``human_box`` 56,
  the frames of 3 of 6 episodes), the teacher's labels (``u_safe`` 111 rows, ``intervened`` 47); in the
  evaluation only forward under the teacher, its second trial (interventions 27 -> 41, closest distance 0.616 ->
  0.752 m). Episode ends and every outcome stayed the same.
- d269dc9 (issue 37, the human seen where the renderer draws it: points on the rendered body, a pixel centre
  covered, the renderer's principal point). Against c269750's files: ``human_box`` (270 of 358 rows, all six
  episodes: half a pixel left and up, and the body's own width), ``human_visible`` (36 rows, episodes 0 and 3),
  ``visible`` (8 rows), the teacher's counterfactual label in episode 0 (``u_safe`` 3 rows, ``intervened`` 2); in
  the evaluation the teacher's interventions and closest distances of il's first trial (5 -> 3) and forward's two
  (2 -> 1, 41 -> 40). Frames, executed commands, states, episode ends and every outcome stayed the same.

It collects ``GOLDEN_COLLECT`` and evaluates ``GOLDEN_EVAL`` with the code it imports and stores what
``tests/dataset/test_throughput_golden.py`` compares: every per-step array but the frames (a
SHA-256 per episode instead), the per-episode arrays, and the evaluation's per-trial summaries
and metrics. The baseline knows no at-rest ending, so the test collects with ``rest_stop_s=None``.
"""

from __future__ import annotations

import hashlib
import json
import sys
import tempfile
from pathlib import Path

import numpy as np

from dcbf.evaluation.closed_loop import evaluate
from teacher_drake.dataset.collect import CollectConfig, collect
from teacher_drake.dataset.store import EPISODE_ARRAYS, open_dataset, step_schema
from teacher_drake.world.simulation import WorldConfig

COLLECT = dict(scene="lobby", nominals=("expert", "il", "forward"), rollouts=("nominal", "teacher"), episodes=1, seed=7, time_limit_s=6.0)
EVAL = dict(scene="lobby", nominals=("il", "forward"), filters=("none", "teacher"), trials=2, seed=3, time_limit_s=8.0)


def dataset_arrays(folder: Path) -> dict[str, np.ndarray]:
    """What the golden keeps of a dataset: step arrays (frames as per-episode SHA-256), episode arrays."""
    ds = open_dataset(folder)
    out = {name: ds.read(name, slice(None)) for name in step_schema(*ds.image_shape, int(ds.meta["n_rays"])) if name != "frames"}
    frames = ds.read("frames", slice(None))
    out["frames_sha256"] = np.array([hashlib.sha256(frames[ds.episode_slice(e)].tobytes()).hexdigest() for e in range(ds.n_episodes)])
    group = ds._group
    for name in EPISODE_ARRAYS:
        out[name] = np.asarray(group[name][: ds.n_episodes])
    return out


def collect_config(**overrides) -> CollectConfig:
    c = dict(COLLECT)
    limit = c.pop("time_limit_s")
    return CollectConfig(**c, world=WorldConfig(time_limit_s=limit), **overrides)


def eval_json() -> list[dict]:
    c = dict(EVAL)
    limit = c.pop("time_limit_s")
    results = evaluate(c["scene"], c["nominals"], c["filters"], trials=c["trials"], seed=c["seed"], num_workers=1, world_config=WorldConfig(time_limit_s=limit), quiet=True)
    return [{"nominal": r.nominal, "filter": r.filter, "metrics": r.metrics, "per_trial": r.per_trial} for r in results]


def main(out: str) -> None:
    out = Path(out)
    with tempfile.TemporaryDirectory() as tmp:
        collect(collect_config(), Path(tmp) / "d", quiet=True)
        np.savez_compressed(out / "throughput_collect.npz", **dataset_arrays(Path(tmp) / "d"))
    (out / "throughput_eval.json").write_text(json.dumps(eval_json(), indent=1) + "\n")


if __name__ == "__main__":
    main(sys.argv[1])
