"""Perception at range: the visibility rule's effect on the teacher, and the encoder candidates' cost.

Two sections, each against a named baseline in the same run:

- ``rule``: ``--episodes`` trials of validation seed ``--seed`` in ``--scene`` (default lobby) (the ``--nominals`` in turn, the teacher
  executing, frames rendered), and at every control step three rules on the same state against the truth, what
  the renderer draws (the human's pixels in its label image, ``World.human_mask``): the world's rule
  (``teacher_drake.world.visibility``: points on the rendered body reaching a pixel centre; dataset schema 3),
  the baseline it replaced (schema 2: points across the 0.5 m footprint disc, the old principal point) and
  schema 1's centre rule. A state is seen when a frame of its history is. Per distance band (camera to the
  human's centre): states, states drawn, and per rule those seen, seen but not drawn, drawn but not seen; the
  states where the teacher's "seen" differs between the world's rule and the baseline, and with it the teacher's
  answer to the same u_nom (u_safe moved by more than 1e-6, and the intervention flag); with ``--student``, that
  student's visibility head on the rendered history: its recall against each label, its false-positive rate
  against the world's, and the ten trials with the most missed states (a trial that waits in front of a person
  contributes hundreds of alike states).
- ``encoders``: per candidate ``StudentConfig`` (``CANDIDATES``; baseline ``stride8``, the shipped encoder),
  ``SafetyFilter.step`` p50 / p99 on one thread (onnxruntime and torch pinned to one thread; random weights,
  which do not change the latency; ``onnx_latency.time_filter``), the exported file's size, and training
  states/s of the frame-sharing step (forward, backward, Adam; 64 states in runs of 16, K = 8 candidates, one
  torch thread).

- ``recall`` (``--runs NAME=RUN_DIR,...``, first the baseline; ``dcbf train`` run folders on the same datasets and
  split seed): each student on its run's held-out episodes (``config.json``'s split), through ``evaluate.evaluate``:
  visibility accuracy beside the majority class, its recall per band of the human's distance
  (``metrics.visibility_by_distance``), logged intervention precision / recall, boundary IoU, the at-rest creep and
  yaw shares near an obstacle (``metrics.hold_still``: issue 36's edge loss against ``--no-edge-loss`` is scored the
  same way), and the run's training rate (``report.json``).

- ``sightings`` (``--students SCENE,...``): each shipped student (``student:SCENE``) on every held-out state of the
  datasets its file names (its split: ``split_seed``, ``val_fraction``), the visibility head's recall per distance
  band split by how the human was seen (``metrics.visibility_by_sighting``): in all three history frames (steady)
  or in one or two (entering or leaving the view), against the band's recall over all visible states (the number
  the issue's targets read), and the share of the band's misses that are transient.

Prints one JSON object and a one-line summary.

    python benchmarks/perception.py [--episodes 6] [--calls 1000] [--steps 10] [--section rule|encoders|both]
    python benchmarks/perception.py --section rule --episodes 200 --student student:lobby [--scene outside --student student:outside]
    python benchmarks/perception.py --section recall --runs stride8=runs/s8,stride4=runs/s4
    python benchmarks/perception.py --section sightings --students outside,library
"""

from __future__ import annotations

import argparse
import json
import os
import tempfile
import time
from pathlib import Path

os.environ.setdefault("OMP_NUM_THREADS", "1")

import numpy as np  # noqa: E402

BANDS_M = (0.0, 1.5, 2.5, 3.5, 4.5, 6.0, 8.0, np.inf)
"""Distance bands of the tables, m (camera to the human's centre)."""
CANDIDATES = {
    "stride8": {},
    "stride4": {"grid_stride": 4},
    "stride4-width24": {"grid_stride": 4, "width": 24},
    "stride8-width32": {"width": 32},
}
"""Encoder candidates: ``StudentConfig`` overrides; ``stride8`` is the shipped encoder (the baseline)."""
STEP_BUDGET_MS = 2.5


def centre_rule(world) -> bool:
    """Schema 1's rule: the human's centre only, 2-D occlusion."""
    from teacher_drake.world.robot import wrap_angle

    p_WC = world.camera_pose()[:2, 3]
    rel = world.walker.state.p_WH - p_WC
    dist = float(np.linalg.norm(rel))
    if dist > world.camera.far_m or dist < 1e-9:
        return dist < 1e-9
    bearing = float(wrap_angle(np.arctan2(rel[1], rel[0]) - world.x[2]))
    if abs(bearing) > 0.5 * np.deg2rad(world.camera.fov_x_deg):
        return False
    return bool(world.footprints.ray_ranges(p_WC, np.array([np.arctan2(rel[1], rel[0])]))[0] >= dist)


def disc_rule(world) -> bool:
    """Schema 2's rule, the baseline: 9 points across the 0.5 m footprint disc (perpendicular to the line of sight) at
    the feet, knees, hips, shoulders and top of the head, inside the W x H rectangle with the principal point at the
    image's corner between the four middle pixels, not hidden by an obstacle."""
    from teacher_drake.world.visibility import project

    cam, body = world.camera, world.trial.human.body
    X_WC = world.camera_pose()
    p_WH = world.walker.state.p_WH
    sight = p_WH - X_WC[:2, 3]
    across = np.array([-sight[1], sight[0]]) / max(float(np.linalg.norm(sight)), 1e-9)
    xy = p_WH[None, :] + np.linspace(-body.radius_m, body.radius_m, 9)[:, None] * across[None, :]
    z = np.array([0.0, 0.25, 0.47, 0.81, 1.0]) * body.height_m
    points = np.concatenate([np.repeat(xy, z.size, axis=0), np.tile(z, 9)[:, None]], axis=1)
    uv, depth = project(X_WC, points, cam.width, cam.height, np.deg2rad(cam.fov_x_deg))
    uv = uv + 0.5  # schema 2's principal point
    clear = (depth >= cam.near_m) & (depth <= cam.far_m)
    if clear.any():
        clear[clear] = ~world.occluders.hidden(X_WC[:3, 3], points[clear])
    return bool(np.any(clear & (uv[:, 0] >= 0) & (uv[:, 0] <= cam.width) & (uv[:, 1] >= 0) & (uv[:, 1] <= cam.height)))


def drawn(world) -> bool:
    """The truth: the renderer draws some pixel of the human in the camera's frame now (its label image)."""
    return bool(world.human_mask().any())


def _band(d: float) -> str:
    k = int(np.searchsorted(BANDS_M, d, side="right")) - 1
    hi = BANDS_M[k + 1]
    return f"{BANDS_M[k]:g}-{hi:g}" if np.isfinite(hi) else f">{BANDS_M[k]:g}"


RULES = ("rendered_body", "disc", "centre")
"""The rules of the ``rule`` section: the world's (schema 3), the baseline (schema 2), schema 1's."""


def rule_section(episodes: int, seed: int, time_limit_s: float, nominals: tuple[str, ...], student: str | None, scene: str = "lobby") -> dict:
    """The three rules against what is drawn, along teacher-executed trials in ``scene`` (see the module docstring)."""
    from dataclasses import replace

    import torch

    from teacher_drake.cbf.perception import human_seen
    from teacher_drake.cbf.teacher import Teacher, teacher_config_for
    from teacher_drake.nominal.registry import load_nominal
    from teacher_drake.observation import HISTORY_LENGTH
    from teacher_drake.progress import progress
    from teacher_drake.seeds import validation_trial_seed
    from teacher_drake.world.scenarios import sample_trial
    from teacher_drake.world.simulation import World, WorldConfig

    torch.set_num_threads(1)
    world = World(scene, WorldConfig(render=True, time_limit_s=time_limit_s))
    teacher = Teacher(teacher_config_for(world))
    policies = {name: load_nominal(name, world) for name in nominals}
    net = None
    if student:
        from student_edge.checkpoint import load_student

        net, _ = load_student(student)
        net.eval()
    stride = world.config.history.stride_steps
    keys = ["states", "drawn"] + [f"{r}_{k}" for r in RULES for k in ("seen", "seen_not_drawn", "drawn_not_seen")]
    keys += ["teacher_seen_differs", "teacher_u_safe_differs", "teacher_intervened_differs"]
    if net is not None:
        keys += [f"student_{k}" for k in ("said", "said_rendered_body", "said_disc", "said_drawn", "said_not_seen")]
    rows: dict[str, dict[str, int]] = {}
    total = dict.fromkeys(keys, 0)
    outcomes, misses = [], []
    for index in progress(range(episodes), desc="rule episodes"):
        trial = sample_trial(world.scene, validation_trial_seed(seed), index)
        name = nominals[index % len(nominals)]
        policy = policies[name]
        obs = world.reset(trial)
        policy.reset(trial)
        history = {"disc": [disc_rule(world)], "centre": [centre_rule(world)], "drawn": [drawn(world)]}
        episode = {"index": index, "nominal": name, "states": 0, "seen": 0, "missed": 0, "missed_3.5-4.5": 0}
        for k in range(int(round(time_limit_s / world.config.history.control_period_s))):
            p = obs.privileged
            idx = [max(0, k - j * stride) for j in range(HISTORY_LENGTH - 1, -1, -1)]
            seen = {"rendered_body": bool(human_seen(p.human_visible))}
            seen.update({r: bool(any(history[r][i] for i in idx)) for r in ("disc", "centre")})
            truth = bool(any(history["drawn"][i] for i in idx))
            u_nom = policy.act(obs)
            step = teacher.filter(p, u_nom)
            counts = {"states": 1, "drawn": truth}
            for r in RULES:
                counts.update({f"{r}_seen": seen[r], f"{r}_seen_not_drawn": seen[r] and not truth, f"{r}_drawn_not_seen": truth and not seen[r]})
            if seen["rendered_body"] != seen["disc"]:
                other = teacher.filter(replace(p, human_visible=np.array([history["disc"][i] for i in idx])), u_nom)
                counts.update(teacher_seen_differs=1, teacher_u_safe_differs=bool(np.max(np.abs(other.u_safe - step.u_safe)) > 1e-6),
                              teacher_intervened_differs=bool(other.intervened != step.intervened))
            if net is not None:
                with torch.no_grad():
                    said = bool(net.visibility_logit(net.encode(torch.from_numpy(np.ascontiguousarray(obs.robot.frames[None])))).item() > 0.0)
                counts.update(student_said=said, student_said_rendered_body=said and seen["rendered_body"], student_said_disc=said and seen["disc"],
                              student_said_drawn=said and truth, student_said_not_seen=said and not seen["rendered_body"])
            d = float(np.linalg.norm(p.human_track[-1] - world.camera_pose()[:2, 3]))
            if net is not None:
                missed = seen["rendered_body"] and not said
                episode.update(states=episode["states"] + 1, seen=episode["seen"] + seen["rendered_body"], missed=episode["missed"] + missed)
                episode["missed_3.5-4.5"] += int(missed and 3.5 <= d < 4.5)
            row = rows.setdefault(_band(d), dict.fromkeys(keys, 0))
            for key, value in counts.items():
                row[key] += int(value)
                total[key] += int(value)
            record = world.step(step.u_safe)
            obs = record.observation
            for r, rule in (("disc", disc_rule), ("centre", centre_rule), ("drawn", drawn)):
                history[r].append(rule(world))
            if record.collision_static or record.collision_human or record.goal_distance_m <= world.config.goal_tolerance_m:
                break
        outcomes.append(int(world.steps))
        misses.append(episode)
    bands = {k: rows[k] for k in sorted(rows, key=lambda s: float(s.lstrip(">").split("-")[0]))}
    if net is not None:
        for row in (*bands.values(), total):
            for label in ("rendered_body", "disc", "drawn"):
                positives = row[f"{label}_seen"] if label != "drawn" else row["drawn"]
                row[f"student_recall_{label}"] = row[f"student_said_{label}"] / positives if positives else None
            negatives = row["states"] - row["rendered_body_seen"]
            row["student_false_positive_rate"] = row["student_said_not_seen"] / negatives if negatives else None
    return {"scene": scene, "episodes": episodes, "validation_seed": seed, "nominals": list(nominals), "student": student, "time_limit_s": time_limit_s,
            "steps_per_episode": outcomes, "total": total, "by_band_m": bands,
            "most_missed_episodes": sorted((e for e in misses if e["missed"]), key=lambda e: -e["missed"])[:10] if net is not None else []}


def training_states_per_s(overrides: dict, steps: int, batch: int = 64, k: int = 8, run: int = 16, stride: int = 3) -> float:
    """States/s of the frame-sharing training step of a student with ``overrides`` on one torch thread."""
    import torch

    from student_edge.model import StudentConfig, StudentNet
    from student_edge.train import loss_of

    torch.set_num_threads(1)
    torch.manual_seed(0)
    cfg = StudentConfig(**overrides)
    frames = torch.randint(0, 256, (batch, 3, cfg.image_height, cfg.image_width, 3), dtype=torch.uint8)
    speed = torch.rand(batch, 1) * 0.8 + 0.1
    u, target = torch.rand(batch * k, 2) * 2 - 1, torch.rand(batch * k, 2) * 2 - 1
    visible = (torch.rand(batch) > 0.5).float()
    state = torch.arange(batch).repeat_interleave(k)
    t = torch.arange(batch)
    now = (t // run) * 10_000 + t % run + 2 * stride
    keys = torch.stack([now - 2 * stride, now - stride, now], dim=1)
    net = StudentNet(cfg)
    opt = torch.optim.Adam(net.parameters(), 1e-3)

    def step():
        feats = net.encode_shared(frames, keys)
        loss, _, _ = loss_of(net.act(feats[state], speed[state], u, clip=False), target, net.visibility_logit(feats), visible, 0.05)
        opt.zero_grad()
        loss.backward()
        opt.step()

    step()
    start = time.perf_counter()
    for _ in range(steps):
        step()
    return batch * steps / (time.perf_counter() - start)


def encoder_section(calls: int, steps: int) -> dict:
    """Latency, file size and training throughput of every candidate (see the module docstring)."""
    import torch

    from export.writer import export_student
    from onnx_latency import time_filter
    from student_edge.checkpoint import default_meta, save_checkpoint
    from student_edge.model import StudentConfig, StudentNet

    torch.set_num_threads(1)
    out = {}
    with tempfile.TemporaryDirectory() as tmp:
        for name, overrides in CANDIDATES.items():
            net = StudentNet(StudentConfig(**overrides))
            gen = torch.Generator().manual_seed(0)
            with torch.no_grad():
                for p in net.parameters():
                    p.copy_(torch.randn(p.shape, generator=gen) * (1.0 / (p[0].numel() if p.ndim > 1 else 4)) ** 0.5)
            meta = {k: v for k, v in default_meta(net.config).items() if k not in ("model_config", "package_version", "report")}
            ckpt = save_checkpoint(Path(tmp) / f"{name}.pt", net.eval(), model_config=net.config, dataset_meta=meta)
            onnx = Path(tmp) / f"{name}.onnx"
            export_student(str(ckpt), onnx)
            frames = np.random.default_rng(0).integers(0, 256, (64, net.config.image_height, net.config.image_width, 3), dtype=np.uint8)
            timing = time_filter(onnx, frames, ["CPUExecutionProvider"], calls, warmup=100)
            out[name] = {"config": overrides, "grid": list(net.encoder.grid), "parameters": sum(p.numel() for p in net.parameters()),
                         "step": timing, "file_bytes": onnx.stat().st_size, "train_states_per_s": training_states_per_s(overrides, steps)}
    base = out["stride8"]
    for row in out.values():
        row["step_p50_vs_baseline"] = row["step"]["p50_ms"] / base["step"]["p50_ms"]
        row["train_vs_baseline"] = row["train_states_per_s"] / base["train_states_per_s"]
        row["within_budget"] = row["step"]["p50_ms"] <= STEP_BUDGET_MS
    return out


def recall_section(runs: dict[str, Path]) -> dict:
    """Held-out perception metrics of trained students (see the module docstring), the first run the baseline."""
    from student_edge.checkpoint import load_student
    from student_edge.evaluate import evaluate
    from student_edge.train import open_datasets

    out = {}
    for name, run in runs.items():
        config = json.loads((run / "config.json").read_text())
        datasets = open_datasets(config["datasets"])
        val = [np.array([r for e in eps for r in range(*ds.episode_slice(e).indices(ds.n_transitions))], dtype=np.int64)
               for ds, eps in zip(datasets, config["split"]["val_episodes"])]
        net, meta = load_student(run / "student.pt")
        scores = evaluate(datasets, val, net=net)
        report = json.loads((run / "report.json").read_text()) if (run / "report.json").is_file() else {}
        out[name] = {"run": str(run), "model": config["model"], "held_out_states": scores["states"],
                     "visibility_accuracy": scores["visibility_accuracy"], "visibility_majority": scores["visibility_majority"],
                     "recall_by_band_m": {k[len("visibility_recall_"):-1]: v for k, v in scores.items() if k.startswith("visibility_recall_")},
                     "false_positive_rate_by_band_m": {k[len("visibility_fpr_"):-1]: v for k, v in scores.items() if k.startswith("visibility_fpr_")},
                     "logged_precision": scores["logged_precision"], "logged_recall": scores["logged_recall"], "boundary_iou": scores.get("boundary_iou"),
                     "rest_near_states": scores["logged_rest_near_states"], "rest_creep_share": scores["logged_rest_creep_share"],
                     "rest_yaw_share": scores["logged_rest_yaw_share"],
                     "train_states_per_s": report.get("states_per_s"), "epochs_done": report.get("epochs_done"), "best_epoch": report.get("best_epoch")}
    return out


def sightings_section(scenes: list[str], chunk: int = 512) -> dict:
    """Per shipped student: its held-out recall per band, steady against transient sightings (module docstring)."""
    import torch

    from student_edge import metrics
    from student_edge.checkpoint import load_student
    from student_edge.train import TrainConfig, make_split, open_datasets

    torch.set_num_threads(1)
    out = {}
    for scene in scenes:
        net, meta = load_student(f"student:{scene}")
        report = meta["report"]
        datasets = open_datasets(report["datasets"])
        split = TrainConfig(split_seed=report["train_config"]["split_seed"], val_fraction=report["train_config"]["val_fraction"])
        parts = {"logits": [], "visible": [], "distance": [], "seen": []}
        for ds, rows in zip(datasets, make_split(datasets, split).rows(datasets, "val")):
            visible = ds.read("visible", rows).astype(bool)
            logits = np.full(rows.size, -np.inf)
            for k in np.arange(0, rows.size, chunk):  # the head on the visible states only: the others are not scored
                sel = np.flatnonzero(visible[k:k + chunk]) + k
                if sel.size:
                    with torch.no_grad():
                        logits[sel] = net.visibility_logit(net.encode(torch.from_numpy(ds.history_frames(rows[sel])))).numpy().ravel()
            parts["logits"].append(logits)
            parts["visible"].append(visible)
            parts["distance"].append(metrics.human_distance(ds.read("x", rows), ds.read("human_track", rows)))
            parts["seen"].append(ds.read("human_visible", rows)[:, 0])
        cat = {k: np.concatenate(v) for k, v in parts.items()}
        out[scene] = {"datasets": report["datasets"], "held_out_states": int(cat["visible"].size),
                      "bands_m": metrics.visibility_by_sighting(cat["logits"], cat["visible"], cat["distance"], cat["seen"])}
    return out


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--section", choices=("rule", "encoders", "both", "recall", "sightings"), default="both")
    parser.add_argument("--students", default="outside", help="sightings section: shipped students' scenes, comma-separated (their datasets must exist)")
    parser.add_argument("--runs", default="", help="recall section: NAME=RUN_DIR,... (dcbf train run folders; the first is the baseline)")
    parser.add_argument("--episodes", type=int, default=6, help="lobby trials of the rule section (default 6)")
    parser.add_argument("--seed", type=int, default=0, help="validation seed of the rule section's trials")
    parser.add_argument("--scene", default="lobby", help="rule section: the built-in scene of its trials (default lobby)")
    parser.add_argument("--nominals", default="expert,il,rl,forward", help="rule section: nominal policies, in turn per trial")
    parser.add_argument("--student", default=None, help="rule section: a student checkpoint (student:lobby) to score on the rendered frames")
    parser.add_argument("--time-limit", type=float, default=30.0, help="episode time limit of the rule section, s")
    parser.add_argument("--calls", type=int, default=1000, help="timed SafetyFilter.step calls per candidate")
    parser.add_argument("--steps", type=int, default=10, help="timed training steps per candidate")
    args = parser.parse_args(argv)
    result: dict = {"load_average_1min": os.getloadavg()[0], "cpus": os.cpu_count()}
    summary = []
    if args.section in ("rule", "both"):
        result["rule"] = rule_section(args.episodes, args.seed, args.time_limit, tuple(n for n in args.nominals.split(",") if n), args.student, args.scene)
        t = result["rule"]["total"]
        summary.append(f"rule: {t['states']} states, {t['drawn']} drawn; seen not drawn / drawn not seen: "
                       + ", ".join(f"{r} {t[f'{r}_seen_not_drawn']}/{t[f'{r}_drawn_not_seen']}" for r in RULES)
                       + f"; teacher seen differs {t['teacher_seen_differs']}, u_safe differs {t['teacher_u_safe_differs']}"
                       + (f"; student recall {t['student_recall_rendered_body']:.3f} (disc label {t['student_recall_disc']:.3f})" if args.student else ""))
    if args.section in ("encoders", "both"):
        result["encoders"] = encoder_section(args.calls, args.steps)
        summary.append("encoders: " + "; ".join(f"{n} step p50 {r['step']['p50_ms']:.2f} ms, {r['file_bytes'] / 1e3:.0f} kB, {r['train_states_per_s']:.0f} states/s"
                                                for n, r in result["encoders"].items()))
    if args.section == "recall":
        runs = {name: Path(path) for name, path in (item.split("=", 1) for item in args.runs.split(",") if item)}
        if not runs:
            parser.error("--section recall needs --runs NAME=RUN_DIR,...")
        result["recall"] = recall_section(runs)
        summary.append("recall: " + "; ".join(
            f"{n} rest creep {r['rest_creep_share']:.3f} yaw {r['rest_yaw_share']:.2f} of {r['rest_near_states']}, "
            f"acc {r['visibility_accuracy']:.2f} (majority {r['visibility_majority']:.2f}), recall "
            + " ".join(f"{b} {'-' if v is None else f'{v:.2f}'}" for b, v in r["recall_by_band_m"].items())
            + ", false positives " + " ".join(f"{b} {'-' if v is None else f'{v:.2f}'}" for b, v in r["false_positive_rate_by_band_m"].items())
            for n, r in result["recall"].items()))
    if args.section == "sightings":
        result["sightings"] = sightings_section([s for s in args.students.split(",") if s])
        fmt = lambda v: "-" if v is None else f"{v:.2f}"  # noqa: E731
        summary.append("sightings: " + "; ".join(
            f"{scene} recall all / steady / transient " + " ".join(f"{b} {fmt(r['recall'])}/{fmt(r['steady_recall'])}/{fmt(r['transient_recall'])}" for b, r in row["bands_m"].items())
            for scene, row in result["sightings"].items()))
    result["load_average_1min_end"] = os.getloadavg()[0]
    print(json.dumps(result, indent=2))
    print(" | ".join(summary))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
