"""Learning curves: the per-epoch CSV of a training run (``metrics.csv``), read back per run or per distill stage.

One row per epoch (``row`` = 'epoch'): the training loss terms, the rate, the learning rate, and the held-out metrics
of that epoch's weights (``evaluate.HeldOut.score``) on the fixed per-epoch subsample of the held-out states
(``held_out_set`` = 'subsample'; 'full' when the subsample is the whole held-out set; the hold-still columns
``val_logged_rest_*`` / ``val_logged_slow_*`` on every held-out state at rest or slow near an obstacle, with
``TrainConfig.hold_every_epoch``), with the stopping rule's state
(``epochs_without_gain``, ``best_epoch``, ``stopped``: why the run ended, on its last epoch's row). With
``TrainConfig.full_every`` k, every k-th epoch's weights are also scored on the full held-out set (``row`` = 'full',
after that epoch's row). After training one more row (``row`` = 'final', ``epoch`` = the best epoch): the best
checkpoint on the full held-out set. Units: losses
and MSEs in squared command units, rates per s, wall time s, ranges and distance bands m, accelerations m/s^2.

The file is shipped beside a student (``ship_curves``: ``student_edge/pretrained/{scene}.curves.csv``) and drawn by
``plots.curves_figure`` (``dcbf plot curves``).
"""

from __future__ import annotations

import csv
import logging
import shutil
from pathlib import Path

from student_edge.metrics import HOLD_STILL_KEYS, VISIBILITY_BANDS_M

_log = logging.getLogger("dcbf.train")

CSV_NAME = "metrics.csv"


def _bands() -> list[str]:
    edges = list(VISIBILITY_BANDS_M)
    return [f"{lo:g}-{hi:g}" for lo, hi in zip(edges[:-1], edges[1:])] + [f">{edges[-1]:g}"]


HELD_OUT_KEYS = (
    "selection_score", "loss", "logged_mse", "mse", "precision", "recall", "logged_precision", "logged_recall",
    "action_error_intervened", "action_error_untouched", "boundary_iou", "visibility_accuracy", "visibility_majority",
    *(f"visibility_recall_{b}m" for b in _bands()), *(f"visibility_fpr_{b}m" for b in _bands()), *(f"logged_{k}" for k in HOLD_STILL_KEYS),
)
"""Held-out metrics of a row (columns ``val_*``; ``selection_score`` is ``evaluate.selection_score``)."""

COLUMNS = (
    "epoch", "row", "held_out_set", "held_out_states",
    "train_loss", "train_action_mse", "train_vis_bce", "lr", "states_per_s", "samples_per_s", "wall_s",
    *(f"val_{k}" for k in HELD_OUT_KEYS),
    "epochs_without_gain", "best_epoch", "stopped",
)
"""The CSV's columns, in order (a row leaves empty what it does not have: the final row has no training terms)."""


class CurveLog:
    """``out/metrics.csv`` (``COLUMNS``) and TensorBoard scalars under ``out/tb``."""

    def __init__(self, out: Path):
        self.path = Path(out) / CSV_NAME
        self.tb = None
        try:
            from torch.utils.tensorboard import SummaryWriter

            self.tb = SummaryWriter(str(Path(out) / "tb"))
        except ImportError:  # tensorboard is optional; the CSV always exists
            _log.warning("tensorboard is not installed: writing metrics.csv only")

    def write(self, row: dict) -> None:
        """Add ``row``: an epoch's row replaces that epoch's rows and every later one's (a resumed run redoes them) and
        drops the final row; a full row replaces that epoch's full row; the final row replaces the previous final row."""
        unknown = sorted(set(row) - set(COLUMNS))
        if unknown:
            raise ValueError(f"curve row has columns outside COLUMNS: {unknown}")
        rows = read_rows(self.path) if self.path.exists() else []
        if row["row"] == "final":
            rows = [r for r in rows if r.get("row", "epoch") != "final"] + [row]
        elif row["row"] == "full":
            rows = [r for r in rows if not (r.get("row") == "full" and int(r["epoch"]) == int(row["epoch"]))] + [row]
        else:
            rows = [r for r in rows if r.get("row", "epoch") in ("epoch", "full") and int(r["epoch"]) < int(row["epoch"])] + [row]
        tmp = self.path.with_name(f".{self.path.name}.tmp")
        with tmp.open("w", newline="") as f:
            w = csv.DictWriter(f, fieldnames=COLUMNS)
            w.writeheader()
            w.writerows({k: ("" if r.get(k) is None else r.get(k)) for k in COLUMNS} for r in rows)
        tmp.replace(self.path)
        if self.tb is not None and row["row"] == "epoch":
            for k, v in row.items():
                if isinstance(v, (int, float)) and not isinstance(v, bool) and k != "epoch":
                    self.tb.add_scalar(k, float(v), int(row["epoch"]))
            self.tb.flush()

    def close(self) -> None:
        if self.tb is not None:
            self.tb.close()


def best_epoch_check(rows: list[dict]) -> dict | None:
    """Do the per-epoch subsample and the full held-out set choose the same epoch? Over the epochs scored on both
    (``row`` 'epoch' on the subsample and 'full'), the epoch of the lowest ``val_selection_score`` on each (the first on
    a tie, as training keeps the first best); None without such an epoch."""
    def scores(kind: str, held_out_set: str) -> dict[int, float]:
        return {int(r["epoch"]): float(r["val_selection_score"]) for r in rows
                if r.get("row", "epoch") == kind and r.get("held_out_set") == held_out_set and r.get("val_selection_score") not in ("", None)}

    sub, full = scores("epoch", "subsample"), scores("full", "full")
    epochs = sorted(set(sub) & set(full))
    if not epochs:
        return None
    on_sub = min(epochs, key=lambda e: (sub[e], e))
    on_full = min(epochs, key=lambda e: (full[e], e))
    return {"epochs": epochs, "subsample_best": on_sub, "full_best": on_full, "agree": on_sub == on_full,
            "full_score_of_subsample_best": full[on_sub], "full_score_best": full[on_full]}


def read_rows(path: str | Path) -> list[dict]:
    """The rows of a curves CSV as dicts of strings ('' = empty)."""
    with Path(path).open() as f:
        return list(csv.DictReader(f))


def stages_of(run: str | Path) -> list[tuple[str, Path]]:
    """(label, CSV path) of each training in ``run``: a CSV file; a ``dcbf train`` folder (its ``metrics.csv``); a
    ``dcbf distill`` folder (``train/student`` then ``round1``, ``round2``, ... in order, those that have one)."""
    run = Path(run)
    if run.is_file():
        return [(run.stem, run)]
    if (run / CSV_NAME).is_file():
        return [(run.name, run / CSV_NAME)]
    found = [("train", run / "train" / "student" / CSV_NAME)] if (run / "train" / "student" / CSV_NAME).is_file() else []
    rounds = sorted((p for p in run.glob("round*/student/" + CSV_NAME)), key=lambda p: int(p.parent.parent.name.removeprefix("round") or 0))
    found += [(p.parent.parent.name, p) for p in rounds]
    if not found:
        raise ValueError(f"{run}: no {CSV_NAME} (give a CSV file, a dcbf train out folder or a dcbf distill folder)")
    return found


def ship_curves(run: str | Path, folder: str | Path, scene: str) -> Path | None:
    """Copy ``run/metrics.csv`` to ``folder/{scene}.curves.csv`` (beside the shipped ``{scene}.pt``); None when the run
    has none (a run from before the curves)."""
    source = Path(run) / CSV_NAME
    if not source.is_file():
        return None
    target = Path(folder) / f"{scene}.curves.csv"
    shutil.copyfile(source, target)
    return target
