"""The tiny distillation the tests run, a scripted validator, a canonical digest of a run folder, and a killable runner.

As a script: ``python distill_script.py KILL`` runs the tiny distillation into the current folder (``--out .``,
so every recorded path is relative and two folders can be compared file by file) and SIGKILLs itself at
KILL: 'STAGE:start' (the stage hook), 'STAGE:episode' (after the stage's first committed episode),
'STAGE:checkpoint' (after its first last.pt), 'STAGE:checking' (while the export's checker runs on the
temporary file, so a half-written export is left behind), 'STAGE:written' (after the export wrote its file,
before the stage is marked done), or 'none'.
"""

from __future__ import annotations

import hashlib
import json
import os
import signal
import sys
from pathlib import Path

from dcbf.evaluation.distill import DistillConfig, validate_on_trials

TINY = DistillConfig(scene="lobby", nominals=("forward",), episodes=1, per_state=2, epochs=2, rounds=2, round_episodes=2, round_epochs=1,
                     validation_trials=1, trials=1, time_limit_s=6.0, seed=0, threads=1)
"""Two rounds, so one can be worse than round 0 and the next better."""
SCRIPTED = {"train": (0.5, 0.5), "round1": (0.0, 0.0), "round2": (1.0, 1.0)}
"""(SR, CFR) the scripted validator reports per student: round 1 worse than round 0 (dropped), round 2 better (kept)."""
TIMING_KEYS = {"wall_s", "time_s", "transitions_per_s", "steady_transitions_per_s", "samples_per_s", "states_per_s", "startup_s", "init_sha256"}
"""JSON keys left out of a digest: wall times and rates, and the SHA-256 of the checkpoint a round started from (its file holds wall times)."""


def scripted_validator(onnx_file: Path, config: DistillConfig, round_index: int) -> dict:
    """The real validation run, with SR and CFR replaced by ``SCRIPTED`` for the student's folder."""
    result = validate_on_trials(onnx_file, config, round_index, quiet=True)
    sr, cfr = SCRIPTED[Path(onnx_file).parent.name]
    return {**result, "SR": sr, "CFR": cfr}


def _drop_timing(value):
    if isinstance(value, dict):
        return {k: _drop_timing(v) for k, v in value.items() if k not in TIMING_KEYS and k != "stages"}
    if isinstance(value, list):
        return [_drop_timing(v) for v in value]
    return value


def digest(folder: Path) -> dict[str, str]:
    """Relative path -> content hash of every file, wall times left out (JSON timing keys, metrics.csv timing
    columns, the report's wall-time table, TensorBoard event files); checkpoints by their weights and epochs."""
    import torch

    out = {}
    for path in sorted(p for p in folder.rglob("*") if p.is_file()):
        rel = path.relative_to(folder).as_posix()
        if "/tb/" in f"/{rel}":
            continue
        if path.suffix == ".pt":
            record = torch.load(path, map_location="cpu", weights_only=False)
            blob = b"".join(t.numpy().tobytes() for t in record["state_dict"].values()) + json.dumps(record.get("report", {}).get("epoch")).encode()
        elif path.suffix == ".json":
            blob = json.dumps(_drop_timing(json.loads(path.read_text())), sort_keys=True).encode()
        elif path.name == "metrics.csv":
            rows = path.read_text().splitlines()
            keep = [k for k, name in enumerate(rows[0].split(",")) if name not in TIMING_KEYS]
            blob = "\n".join(",".join(r.split(",")[k] for k in keep) for r in rows).encode()
        elif path.name == "report.md":
            blob = path.read_text().split("## Wall time per stage")[0].encode()
        else:
            blob = path.read_bytes()
        out[rel] = hashlib.sha256(blob).hexdigest()
    return out


def run_killable(kill: str) -> None:
    from dcbf.evaluation.distill import main
    from student_edge import train as train_module
    from export import writer
    from teacher_drake.dataset.store import DatasetWriter

    stage = [""]
    die = lambda: os.kill(os.getpid(), signal.SIGKILL)  # noqa: E731

    def hook(name: str, phase: str) -> None:
        stage[0] = name
        if kill == f"{name}:{phase}":
            die()

    append, save, export, check = DatasetWriter.append_episode, train_module.save_checkpoint, writer.export_student, writer.check_student_onnx

    def append_then_die(self, episode):
        append(self, episode)
        if kill == f"{stage[0]}:episode":
            die()

    def save_then_die(path, *args, **kwargs):
        save(path, *args, **kwargs)
        if Path(path).name == "last.pt" and kill == f"{stage[0]}:checkpoint":
            die()

    def export_then_die(*args, **kwargs):
        result = export(*args, **kwargs)
        if kill == f"{stage[0]}:written":
            die()
        return result

    def die_while_checking(*args, **kwargs):
        if kill == f"{stage[0]}:checking":
            die()
        return check(*args, **kwargs)

    DatasetWriter.append_episode = append_then_die
    writer.check_student_onnx = die_while_checking
    train_module.save_checkpoint = save_then_die
    writer.export_student = export_then_die
    main(TINY, Path("."), quiet=True, hook=hook, validator=scripted_validator)


if __name__ == "__main__":
    sys.exit(run_killable(sys.argv[1]))
