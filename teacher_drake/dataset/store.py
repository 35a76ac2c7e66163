"""The dataset store: a replay buffer on disk (zarr v3), written episode by episode, read in chunks.

Layout of a dataset folder DIR (one ``dcbf collect`` output; ``dcbf augment DIR`` adds to it):

- ``DIR/dataset.json``: ``schema_version``, ``package_version``, ``config`` (what produced the
  data: collect settings, teacher, world, nominal policy files with SHA-256), ``config_hash``
  (SHA-256 of the canonical JSON of ``config``) and the quantities a reader needs without the
  config: image size, history stride D (control steps), control period, action box, v_max, field of
  view, ray count and bearings, and the code tables of the per-episode arrays.
- ``DIR/store.zarr``: one zarr v3 group of flat per-step arrays with T rows (one per logged
  control step, episodes back to back; see ``step_schema``), per-episode arrays with E rows
  (``episode_ends`` = exclusive end row of each episode, ``episode_*``), and after augmentation
  ``aug/*`` with S rows, K - 1 per state in state order (``AUG_ARRAYS``).

A frame is stored once; the history (t-2D, t-D, t) of row t is ``history[t]``, three global row
indices into ``frames`` (clamped to the episode's first row before 2D steps have passed), so a
history is an index, never a copy.

Crash safety. The only thing a reader trusts is the group attribute ``committed`` (episodes,
transitions, feasible transitions) and, for augmentation, ``augment`` (states covered, samples).
An episode is appended by writing its rows past the committed end and then rewriting the
attribute; zarr's local store writes every chunk and metadata file atomically (temporary file,
then rename), so a ``kill -9`` at any moment leaves the committed prefix intact and at most some
rows past it, which the next writer truncates. Readers see whole episodes only.

Buffered writes. Writing each episode as it comes would rewrite the partly filled compressed chunk
of every array (8192 rows) and 20 metadata files per episode, which cost as much per transition as
the teacher. A writer opened with ``commit_s > 0`` (``dcbf collect``: 10 s) instead keeps finished episodes in
memory and commits them together, at least every ``commit_s`` seconds and whenever ``COMMIT_ROWS``
rows wait (and on ``flush`` or ``close``): each episode is still committed whole or not at all, and
a ``kill -9`` loses at most the episodes of the last ``commit_s`` seconds, which the resumed run
collects again identically. ``commit_s = 0`` (the default) commits every episode as it is appended.
"""

from __future__ import annotations

import fcntl
import hashlib
import json
import os
import shutil
import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import zarr
from zarr.codecs import ZstdCodec

SCHEMA_VERSION = 3
"""Bumped whenever the layout or the visibility rule changes; readers take every version in
``READABLE_VERSIONS``, writers append episodes only to a dataset of this version (augmenting an older one is
fine: it adds no per-step rows). 1: the first layout. 2: ``human_box`` added, and ``human_visible`` /
``visible`` follow the body-point rule (``teacher_drake.world.visibility``; version 1 tested the human's centre
only). 3: the same layout; the body points lie on the rendered body (turned by the human's heading) and must
reach a pixel's centre, and ``human_box`` is in the renderer's pixel grid (version 2's points spanned the
0.5 m footprint disc, and its boxes sit half a pixel right of and below the rendered person)."""
READABLE_VERSIONS = (1, 2, 3)
"""Schema versions this package reads; a version-1 dataset has no ``human_box``."""
META_FILE = "dataset.json"
STORE_DIR = "store.zarr"
LOCK_FILE = "writer.lock"
ROLLOUTS = ("nominal", "teacher", "student")
"""Rollout types: 'nominal' executes u_nom (the teacher's answer is a counterfactual label), 'teacher' executes u_safe,
'student' executes a student filter's output (DAgger: the teacher labels the states the student itself reaches)."""
OUTCOMES = ("success", "S", "D", "TO", "at_rest")
"""Episode outcomes, coded by index in ``episode_outcome``: evaluation's four (``episode.OUTCOMES``), then
'at_rest', collection's own ending (the robot stood still for ``CollectConfig.rest_stop_s``; never an
evaluation outcome). Appending it kept the codes of the four, so datasets collected before it read as
they did (schema version unchanged); a reader decodes with the table in ``dataset.json`` (``outcomes``)."""

COMMIT_ROWS = 4096
"""A buffering writer commits as soon as this many rows wait (bounds the buffer: ~40 MB of 80x40 frames)."""

FRAME_CHUNK_ROWS = 64
STEP_CHUNK_ROWS = 8192
AUG_CHUNK_ROWS = 65536

EPISODE_ARRAYS: dict[str, str] = {
    "episode_ends": "int64",
    "episode_nominal": "int16",
    "episode_rollout": "int8",
    "episode_trial_seed": "int64",
    "episode_trial_index": "int64",
    "episode_outcome": "int8",
}
"""Per-episode arrays (E,): exclusive end row; index into meta ``nominals``; index into ``ROLLOUTS``;
trial seed and index (``scenarios.sample_trial``); index into ``OUTCOMES``."""

AUG_ARRAYS: dict[str, tuple[str, tuple[int, ...]]] = {
    "aug/state": ("int64", ()),
    "aug/u": ("float32", (2,)),
    "aug/u_safe": ("float32", (2,)),
    "aug/feasible": ("bool", ()),
    "aug/intervened": ("bool", ()),
    "aug/kind": ("int8", ()),
}
"""Augmented samples (S,): transition row, candidate (a, omega), teacher label (NaN where infeasible),
feasible, intervened, and how the candidate was drawn (index into ``augment.KINDS``)."""


class DatasetError(ValueError):
    """A dataset folder that cannot be read or written as asked (the message says why and what to do)."""


def step_schema(height: int, width: int, n_rays: int, n_humans: int = 1, version: int = SCHEMA_VERSION) -> dict[str, tuple[str, tuple[int, ...]]]:
    """Per-step arrays of schema ``version``: name -> (dtype, shape after the leading T axis). Units SI, frame W.

    frames uint8 (H, W, 3) RGB at the step; history int64 (3,) global rows of t-2D, t-D, t; speed m/s;
    u_nom (a m/s^2, omega rad/s); u_safe the teacher's label for u_nom (NaN where infeasible);
    u_exec the command sent to the world (u_nom, or the teacher's output incl. its braking fallback);
    feasible, intervened (label differs from u_nom); visible (the first human seen at t-2D, t-D or t:
    ``perception.human_seen``; version 1: at t); x robot state (px, py, psi, v); ray_ranges m (inf = no hit);
    human_track (per human) positions at t-3D, t-2D, t-D, t; human_visible at t-2D, t-D, t; human_radius m;
    human_box (version >= 2, per human) its box in the step's frame, (u_left, u_right, v_top, v_bottom) px,
    NaN where not visible (``visibility.HumanView.box_px``).
    """
    schema = {
        "frames": ("uint8", (height, width, 3)),
        "history": ("int64", (3,)),
        "speed": ("float32", ()),
        "u_nom": ("float32", (2,)),
        "u_safe": ("float32", (2,)),
        "u_exec": ("float32", (2,)),
        "feasible": ("bool", ()),
        "intervened": ("bool", ()),
        "visible": ("bool", ()),
        "x": ("float64", (4,)),
        "ray_ranges": ("float32", (n_rays,)),
        "human_track": ("float64", (n_humans, 4, 2)),
        "human_visible": ("bool", (n_humans, 3)),
        "human_radius": ("float32", (n_humans,)),
    }
    if version >= 2:
        schema["human_box"] = ("float32", (n_humans, 4))
    return schema


def config_hash(config: Mapping[str, Any]) -> str:
    """SHA-256 of the canonical JSON (sorted keys, no whitespace) of ``config``."""
    return hashlib.sha256(json.dumps(config, sort_keys=True, separators=(",", ":")).encode()).hexdigest()


def _write_json_atomic(path: Path, data: Mapping[str, Any]) -> None:
    tmp = path.with_name(f".{path.name}.{os.getpid()}.partial")
    tmp.write_text(json.dumps(data, indent=2, sort_keys=True) + "\n")
    tmp.replace(path)


def _read_meta(folder: Path) -> dict[str, Any]:
    path = folder / META_FILE
    if not path.is_file():
        raise DatasetError(f"{folder}: no {META_FILE}; not a dataset folder (create one with `dcbf collect --out {folder}`)")
    try:
        meta = json.loads(path.read_text())
    except json.JSONDecodeError as err:
        raise DatasetError(f"{path}: not valid JSON ({err}); the folder is damaged, collect it again") from err
    version = meta.get("schema_version")
    if version not in READABLE_VERSIONS:
        raise DatasetError(
            f"{path}: schema_version {version!r}, this package reads {READABLE_VERSIONS}; collect the dataset again with this version"
        )
    return meta


def _diff(old: Any, new: Any, prefix: str = "") -> list[str]:
    """Human-readable differences between two JSON values ('a.b: old -> new')."""
    if isinstance(old, dict) and isinstance(new, dict):
        out: list[str] = []
        for key in sorted(set(old) | set(new)):
            out += _diff(old.get(key), new.get(key), f"{prefix}{key}.")
        return out
    return [] if old == new else [f"{prefix.rstrip('.')}: {json.dumps(old)} -> {json.dumps(new)}"]


@dataclass(frozen=True)
class EpisodeData:
    """One finished episode, ready to append: per-step arrays with n rows and the episode's fields."""

    steps: dict[str, np.ndarray]
    """``step_schema`` name -> (n, ...) array; ``history`` holds episode-local rows (0 = first step)."""
    nominal: int
    """Index into meta ``nominals``."""
    rollout: int
    """Index into ``ROLLOUTS``."""
    trial_seed: int
    trial_index: int
    outcome: int
    """Index into ``OUTCOMES``."""

    @property
    def n_steps(self) -> int:
        return int(len(self.steps["speed"]))


def _lock(folder: Path):
    """An exclusive lock on ``folder`` (released by ``close`` or when the process dies, kill -9 included)."""
    handle = open(folder / LOCK_FILE, "a")  # noqa: SIM115 - held for the writer's lifetime
    try:
        fcntl.flock(handle, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except BlockingIOError:
        handle.close()
        raise DatasetError(f"{folder} is being written by another process (dcbf collect or augment); wait for it or use another folder") from None
    return handle


class DatasetWriter:
    """Appends whole episodes and augmentation blocks to a dataset folder; one writer per folder at a time (locked).

    Use ``DatasetWriter.open(folder, meta)``: it creates the folder, or reopens one written with the
    same ``config`` (another config is refused) and truncates anything past the committed prefix.
    ``close()`` (or a ``with`` block) releases the folder.
    """

    def __init__(self, folder: Path, meta: dict[str, Any], group: zarr.Group, lock, commit_s: float = 0.0, commit_rows: int = COMMIT_ROWS) -> None:
        self.folder = folder
        self.meta = meta
        self.group = group
        self._lock = lock
        self.commit_s = float(commit_s)
        """Commit buffered episodes at least this often, s (0: every episode as it is appended)."""
        self.commit_rows = int(commit_rows)
        """... and once this many rows wait."""
        self._pending: list[EpisodeData] = []
        self._pending_rows = 0
        self._last_commit = time.monotonic()
        self._schema = step_schema(meta["image_height"], meta["image_width"], meta["n_rays"], version=int(meta["schema_version"]))

    def close(self) -> None:
        """Commit the buffered episodes and release the folder's lock; the writer cannot be used afterwards."""
        if self._lock is not None:
            try:
                self.flush()
            finally:
                self._lock.close()
                self._lock = None

    def __enter__(self) -> DatasetWriter:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    @classmethod
    def open(cls, folder: str | Path, meta: dict[str, Any], *, commit_s: float = 0.0, commit_rows: int = COMMIT_ROWS) -> DatasetWriter:
        """Create ``folder`` for ``meta`` (must hold ``config``; hash and schema are added) or reopen it to resume.

        ``commit_s``: commit buffered episodes at least this often, s (0: each as it is appended);
        ``commit_rows``: and once this many rows wait.
        """
        if not (commit_s >= 0.0 and commit_rows >= 1):
            raise ValueError(f"commit_s must be >= 0 s and commit_rows >= 1, got {commit_s} and {commit_rows}")
        folder = Path(folder)
        meta = {**meta, "schema_version": SCHEMA_VERSION, "config_hash": config_hash(meta["config"])}
        if (folder / META_FILE).exists():
            lock = _lock(folder)
            try:
                return cls._reopen(folder, meta, lock, commit_s, commit_rows)
            except BaseException:
                lock.close()
                raise
        ours = {STORE_DIR, LOCK_FILE}
        if folder.exists() and any(p.name not in ours and not p.name.endswith(".partial") for p in folder.iterdir()):
            raise DatasetError(f"{folder} exists and is not a dataset folder; choose another --out or empty it")
        folder.mkdir(parents=True, exist_ok=True)
        lock = _lock(folder)
        try:
            return cls._create(folder, meta, lock, commit_s, commit_rows)
        except BaseException:
            lock.close()
            raise

    @classmethod
    def _reopen(cls, folder: Path, meta: dict[str, Any], lock, commit_s: float, commit_rows: int) -> DatasetWriter:
        old = _read_meta(folder)
        if old.get("config_hash") != meta["config_hash"]:
            changes = _diff(old.get("config"), meta["config"])
            shown = "; ".join(changes[:6]) + (f"; ... ({len(changes)} differences)" if len(changes) > 6 else "")
            raise DatasetError(
                f"{folder} holds a dataset collected with a different config ({shown}); "
                "rerun with the same arguments to resume it, or choose another --out"
            )
        writer = cls(folder, old, zarr.open_group(folder / STORE_DIR, mode="r+"), lock, commit_s, commit_rows)
        writer._repair()
        return writer

    @classmethod
    def _create(cls, folder: Path, meta: dict[str, Any], lock, commit_s: float, commit_rows: int) -> DatasetWriter:
        # A store without dataset.json is a creation a crash interrupted: start it again.
        shutil.rmtree(folder / STORE_DIR, ignore_errors=True)
        group = zarr.open_group(folder / STORE_DIR, mode="w", zarr_format=3)
        compressors = ZstdCodec(level=3)
        schema = step_schema(meta["image_height"], meta["image_width"], meta["n_rays"])
        for name, (dtype, tail) in schema.items():
            rows = FRAME_CHUNK_ROWS if name == "frames" else STEP_CHUNK_ROWS
            group.create_array(name, shape=(0, *tail), chunks=(rows, *tail), dtype=dtype, compressors=compressors, fill_value=0)
        for name, dtype in EPISODE_ARRAYS.items():
            group.create_array(name, shape=(0,), chunks=(4096,), dtype=dtype, compressors=compressors, fill_value=0)
        group.attrs.update({"committed": {"episodes": 0, "transitions": 0, "feasible": 0}, "schema_version": SCHEMA_VERSION})
        # dataset.json last: a folder without it is not a dataset, so a crash here leaves nothing half-made.
        _write_json_atomic(folder / META_FILE, meta)
        return cls(folder, meta, group, lock, commit_s, commit_rows)

    # -- state -------------------------------------------------------------------------------------

    @property
    def committed(self) -> dict[str, int]:
        """What readers see: episodes, transitions and feasible transitions on disk (buffered ones not yet)."""
        return dict(self.group.attrs["committed"])

    @property
    def episodes(self) -> int:
        """Episodes appended so far: committed plus buffered (the next episode's position)."""
        return int(self.group.attrs["committed"]["episodes"]) + len(self._pending)

    @property
    def augment_state(self) -> dict[str, Any] | None:
        return self.group.attrs.get("augment")

    def _repair(self) -> None:
        """Truncate every array to the committed prefix (rows of an episode or block a crash left half-written)."""
        c = self.committed
        names = list(self._schema)
        for name in names:
            if self.group[name].shape[0] != c["transitions"]:
                self.group[name].resize((c["transitions"], *self.group[name].shape[1:]))
        for name in EPISODE_ARRAYS:
            if self.group[name].shape[0] != c["episodes"]:
                self.group[name].resize((c["episodes"],))
        aug = self.augment_state
        if "aug" in self.group:
            samples = 0 if aug is None else int(aug["samples"])
            for name in AUG_ARRAYS:
                if name in self.group and self.group[name].shape[0] != samples:
                    self.group[name].resize((samples, *self.group[name].shape[1:]))
        for partial in (self.folder / STORE_DIR).rglob("*.partial"):
            partial.unlink(missing_ok=True)

    # -- episodes ----------------------------------------------------------------------------------

    def append_episode(self, episode: EpisodeData) -> None:
        """Check ``episode`` and buffer it; the buffer is committed once it is ``commit_s`` old or ``commit_rows`` long."""
        if int(self.meta["schema_version"]) != SCHEMA_VERSION:
            raise DatasetError(
                f"{self.folder} has schema_version {self.meta['schema_version']}, this package writes {SCHEMA_VERSION} "
                "(another visibility rule): its episodes cannot be extended; collect into a new folder"
            )
        n = episode.n_steps
        if set(episode.steps) != set(self._schema):
            raise DatasetError(f"episode arrays {sorted(episode.steps)} differ from the schema {sorted(self._schema)}")
        if n < 1:
            raise DatasetError("an episode needs at least one step")
        for name, (_, tail) in self._schema.items():
            value = np.asarray(episode.steps[name])
            if value.shape != (n, *tail):
                raise DatasetError(f"episode array {name!r} has shape {value.shape}, expected {(n, *tail)}")
        history = np.asarray(episode.steps["history"])
        if history.min() < 0 or history.max() >= n:
            raise DatasetError(f"history indices must lie in [0, {n}) (episode-local rows)")
        self._pending.append(episode)
        self._pending_rows += n
        if self._pending_rows >= self.commit_rows or time.monotonic() - self._last_commit >= self.commit_s:
            self.flush()

    def flush(self) -> None:
        """Write the buffered episodes after the committed rows, then commit them all (the one atomic step)."""
        if not self._pending:
            return
        c = self.committed
        start, e = c["transitions"], c["episodes"]
        episodes = self._pending
        lengths = np.array([ep.n_steps for ep in episodes], dtype=np.int64)
        offsets = start + np.concatenate([[0], np.cumsum(lengths)[:-1]])
        n = int(lengths.sum())
        for name, (dtype, tail) in self._schema.items():
            parts = [np.asarray(ep.steps[name]).astype(dtype, copy=False) for ep in episodes]
            if name == "history":
                parts = [part + offset for part, offset in zip(parts, offsets)]
            array = self.group[name]
            array.resize((start + n, *tail))
            array[start : start + n] = np.concatenate(parts)
        columns = {
            "episode_ends": offsets + lengths,
            "episode_nominal": [ep.nominal for ep in episodes],
            "episode_rollout": [ep.rollout for ep in episodes],
            "episode_trial_seed": [ep.trial_seed for ep in episodes],
            "episode_trial_index": [ep.trial_index for ep in episodes],
            "episode_outcome": [ep.outcome for ep in episodes],
        }
        for name, values in columns.items():
            self.group[name].resize((e + len(episodes),))
            self.group[name][e:] = np.asarray(values, dtype=EPISODE_ARRAYS[name])
        feasible = sum(int(np.count_nonzero(ep.steps["feasible"])) for ep in episodes)
        self.group.attrs["committed"] = {"episodes": e + len(episodes), "transitions": start + n, "feasible": c["feasible"] + feasible}
        self._pending, self._pending_rows = [], 0
        self._last_commit = time.monotonic()

    # -- augmentation ------------------------------------------------------------------------------

    def start_augmentation(self, settings: dict[str, Any]) -> int:
        """Begin or resume augmentation with ``settings`` (must hold ``per_state``); returns the first state to do.

        The same settings resume where a previous run stopped (0 extra work when complete); other
        settings replace the previous augmentation.
        """
        self.flush()
        aug = self.augment_state
        if aug is not None and aug["settings"] == settings:
            return int(aug["states"])
        if "aug" in self.group:
            del self.group["aug"]
        if "augment" in self.group.attrs:
            del self.group.attrs["augment"]
        compressors = ZstdCodec(level=3)
        for name, (dtype, tail) in AUG_ARRAYS.items():
            self.group.create_array(name, shape=(0, *tail), chunks=(AUG_CHUNK_ROWS, *tail), dtype=dtype, compressors=compressors, fill_value=0)
        self.group.attrs["augment"] = {"settings": settings, "states": 0, "samples": 0, "feasible": 0}
        return 0

    def append_augmentation(self, stop_state: int, block: Mapping[str, np.ndarray]) -> None:
        """Append the samples of states [covered, stop_state) (``AUG_ARRAYS`` names) and commit them."""
        aug = dict(self.augment_state or {})
        if not aug:
            raise DatasetError("call start_augmentation first")
        start = int(aug["samples"])
        n = len(block["aug/state"])
        for name, (dtype, tail) in AUG_ARRAYS.items():
            value = np.asarray(block[name])
            if value.shape != (n, *tail):
                raise DatasetError(f"augmentation array {name!r} has shape {value.shape}, expected {(n, *tail)}")
            array = self.group[name]
            array.resize((start + n, *tail))
            array[start : start + n] = value.astype(dtype, copy=False)
        aug.update(states=int(stop_state), samples=start + n, feasible=int(aug["feasible"]) + int(np.count_nonzero(block["aug/feasible"])))
        self.group.attrs["augment"] = aug


class Dataset:
    """Read access to a dataset folder (``open_dataset``). Reads only the chunks a request touches."""

    def __init__(self, folder: Path, meta: dict[str, Any], group: zarr.Group) -> None:
        self.folder = folder
        self.meta = meta
        self._group = group
        committed = dict(group.attrs["committed"])
        self.n_episodes = int(committed["episodes"])
        self.n_transitions = int(committed["transitions"])
        self._feasible = int(committed["feasible"])
        self._aug = group.attrs.get("augment")
        self.episode_ends = np.asarray(group["episode_ends"][: self.n_episodes], dtype=np.int64)

    @property
    def config_hash(self) -> str:
        return str(self.meta["config_hash"])

    @property
    def image_shape(self) -> tuple[int, int]:
        """(H, W) of every frame, px."""
        return int(self.meta["image_height"]), int(self.meta["image_width"])

    @property
    def history_stride(self) -> int:
        """D, control steps between history frames."""
        return int(self.meta["history_stride"])

    @property
    def aug_states(self) -> int:
        """Transition rows [0, aug_states) carry augmented samples (0 before augmentation)."""
        return 0 if self._aug is None else int(self._aug["states"])

    @property
    def aug_per_state(self) -> int:
        """Augmented candidates per covered state (K - 1; 0 before augmentation)."""
        return 0 if self._aug is None else int(self._aug["settings"]["per_state"]) - 1

    @property
    def aug_settings(self) -> dict[str, Any] | None:
        """The augmentation's settings (``augment.AugmentConfig.settings``), None before augmentation."""
        return None if self._aug is None else dict(self._aug["settings"])

    @property
    def n_samples(self) -> int:
        """Labelled feasible samples: feasible transitions plus feasible augmented samples."""
        return self._feasible + (0 if self._aug is None else int(self._aug["feasible"]))

    @property
    def n_feasible(self) -> int:
        """Transitions whose QP was feasible (the logged command is a training sample)."""
        return self._feasible

    @property
    def n_aug_samples(self) -> int:
        """Augmented samples stored, feasible or not."""
        return 0 if self._aug is None else int(self._aug["samples"])

    def episode_slice(self, e: int) -> slice:
        """Transition rows of episode ``e``."""
        if not 0 <= e < self.n_episodes:
            raise IndexError(f"episode {e} out of range [0, {self.n_episodes})")
        return slice(int(self.episode_ends[e - 1]) if e else 0, int(self.episode_ends[e]))

    @property
    def episodes(self) -> list[dict[str, Any]]:
        """One dict per episode: index, nominal (spec), rollout, trial_seed, trial_index, outcome, start, stop."""
        g, n = self._group, self.n_episodes
        cols = {name: np.asarray(g[name][:n]) for name in EPISODE_ARRAYS}
        starts = np.concatenate([[0], self.episode_ends[:-1]]).astype(np.int64)
        nominals = self.meta["nominals"]
        outcomes = self.meta.get("outcomes", OUTCOMES)
        return [
            {
                "index": e,
                "nominal": nominals[int(cols["episode_nominal"][e])],
                "rollout": ROLLOUTS[int(cols["episode_rollout"][e])],
                "trial_seed": int(cols["episode_trial_seed"][e]),
                "trial_index": int(cols["episode_trial_index"][e]),
                "outcome": outcomes[int(cols["episode_outcome"][e])],
                "start": int(starts[e]),
                "stop": int(self.episode_ends[e]),
            }
            for e in range(n)
        ]

    def _rows(self, rows: Any, limit: int) -> np.ndarray:
        if isinstance(rows, slice):
            return np.arange(limit)[rows]
        index = np.asarray(rows)
        if index.ndim == 0:
            index = index[None]
        if index.ndim != 1 or not (index.size == 0 or np.issubdtype(index.dtype, np.integer)):
            raise DatasetError(f"rows must be a slice or a 1-D array of integers, got {index.dtype} {index.shape}")
        if index.size and (index.min() < 0 or index.max() >= limit):
            raise DatasetError(f"rows must lie in [0, {limit}), got [{index.min()}, {index.max()}]")
        return index.astype(np.int64)

    def _gather(self, name: str, index: np.ndarray) -> np.ndarray:
        array = self._group[name]
        if index.size == 0:
            return np.empty((0, *array.shape[1:]), dtype=array.dtype)
        lo, hi = int(index.min()), int(index.max()) + 1
        if hi - lo == index.size and np.all(np.diff(index) == 1):
            return np.asarray(array[lo:hi])
        unique, inverse = np.unique(index, return_inverse=True)
        return np.asarray(array.get_orthogonal_selection((unique,)))[inverse]

    def read(self, name: str, rows: Any) -> np.ndarray:
        """Per-step array ``name`` (``step_schema``) at transition ``rows`` (a slice or int array, any order)."""
        if name not in self._group or name.startswith("episode_") or name.startswith("aug"):
            raise DatasetError(f"no per-step array {name!r}; known: {', '.join(self._step_names())}")
        return self._gather(name, self._rows(rows, self.n_transitions))

    @property
    def schema_version(self) -> int:
        """The layout the dataset was written with (``SCHEMA_VERSION``; 1 has no ``human_box``)."""
        return int(self.meta["schema_version"])

    def _step_names(self) -> list[str]:
        return list(step_schema(*self.image_shape, int(self.meta["n_rays"]), version=self.schema_version))

    def history_frames(self, rows: Any) -> np.ndarray:
        """uint8 (n, 3, H, W, 3): the frames t-2D, t-D, t of each row (oldest first), gathered through ``history``."""
        history = self.read("history", rows)
        frames = self._gather("frames", history.reshape(-1))
        return frames.reshape(history.shape[0], 3, *frames.shape[1:])

    def samples(self, rows: Any) -> dict[str, np.ndarray]:
        """Every labelled feasible sample whose state is in ``rows``: the logged u_nom first, then the augmented ones.

        Returns ``state`` (P,) transition row, ``u`` (P, 2) candidate, ``u_safe`` (P, 2) label,
        ``intervened`` (P,) bool.
        """
        index = self._rows(rows, self.n_transitions)
        feasible = self._gather("feasible", index)
        logged = index[feasible]
        parts = {
            "state": [logged],
            "u": [self._gather("u_nom", index)[feasible]],
            "u_safe": [self._gather("u_safe", index)[feasible]],
            "intervened": [self._gather("intervened", index)[feasible]],
        }
        k = self.aug_per_state
        covered = index[index < self.aug_states]
        if k and covered.size:
            aug = (covered[:, None] * k + np.arange(k)).reshape(-1)
            ok = self._gather("aug/feasible", aug)
            parts["state"].append(np.repeat(covered, k)[ok])
            parts["u"].append(self._gather("aug/u", aug)[ok])
            parts["u_safe"].append(self._gather("aug/u_safe", aug)[ok])
            parts["intervened"].append(self._gather("aug/intervened", aug)[ok])
        return {key: np.concatenate(value) for key, value in parts.items()}

    def read_augmented(self, name: str, samples: Any) -> np.ndarray:
        """Augmentation array ``name`` ('state', 'u', 'u_safe', 'feasible', 'intervened', 'kind') at sample rows."""
        key = name if name.startswith("aug/") else f"aug/{name}"
        if key not in AUG_ARRAYS:
            raise DatasetError(f"no augmentation array {name!r}; known: {', '.join(n[4:] for n in AUG_ARRAYS)}")
        if self._aug is None:
            raise DatasetError(f"{self.folder} is not augmented yet; run `dcbf augment {self.folder}`")
        return self._gather(key, self._rows(samples, self.n_aug_samples))

    def history_age_s(self, rows: Any) -> np.ndarray:
        """(n, 3) age of the frames t-2D, t-D, t of each row, s (rows are consecutive control steps)."""
        history = self.read("history", rows)
        return (history[:, 2:3] - history).astype(np.float64) * float(self.meta["control_period_s"])

    def privileged(self, rows: Any):
        """``teacher.PrivilegedBatch`` of the first human at ``rows`` (imports the teacher: CasADi, numba; no Drake)."""
        from teacher_drake.cbf.teacher import PrivilegedBatch

        index = self._rows(rows, self.n_transitions)
        bearings = np.asarray(self.meta["ray_bearings"], dtype=np.float64)
        return PrivilegedBatch(
            x=self._gather("x", index),
            ray_bearings=np.broadcast_to(bearings, (index.size, bearings.size)),
            ray_ranges=self._gather("ray_ranges", index).astype(np.float64),
            human_track=self._gather("human_track", index)[:, 0],
            human_visible=self._gather("human_visible", index)[:, 0],
            stride_s=np.full(index.size, self.history_stride * float(self.meta["control_period_s"])),
            human_radius=self._gather("human_radius", index)[:, 0].astype(np.float64),
            history_age_s=self.history_age_s(index),
        )


def open_dataset(folder: str | Path) -> Dataset:
    """Open a dataset folder for reading; ``DatasetError`` (a ValueError) with the reason and a remedy."""
    folder = Path(folder)
    if not folder.is_dir():
        raise DatasetError(f"{folder}: no such dataset folder (create one with `dcbf collect --out {folder}`)")
    meta = _read_meta(folder)
    try:
        group = zarr.open_group(folder / STORE_DIR, mode="r")
    except (FileNotFoundError, zarr.errors.GroupNotFoundError) as err:
        raise DatasetError(f"{folder}: {STORE_DIR} is missing or damaged ({err}); collect the dataset again") from err
    if "committed" not in group.attrs:
        raise DatasetError(f"{folder}: {STORE_DIR} has no committed episodes record; collect the dataset again")
    return Dataset(folder, meta, group)


def episode_source_counts(ds: Dataset) -> list[dict[str, Any]]:
    """One entry per (nominal, rollout) in config order: nominal, rollout, episodes, transitions."""
    config = ds.meta["config"].get("collect", {})
    counts = {(n, r): [0, 0] for n in config.get("nominals", ()) for r in config.get("rollouts", ())}
    for ep in ds.episodes:
        entry = counts.setdefault((ep["nominal"], ep["rollout"]), [0, 0])
        entry[0] += 1
        entry[1] += ep["stop"] - ep["start"]
    return [{"nominal": n, "rollout": r, "episodes": c[0], "transitions": c[1]} for (n, r), c in counts.items()]


def iter_chunks(ds: Dataset, names: Sequence[str], rows: int = STEP_CHUNK_ROWS):
    """Yield (start, {name: array}) over all transitions in blocks of ``rows`` (streaming statistics)."""
    for start in range(0, ds.n_transitions, rows):
        stop = min(start + rows, ds.n_transitions)
        yield start, {name: ds.read(name, slice(start, stop)) for name in names}
