"""Training data for the student, streamed from dataset stores (``teacher_drake.dataset.store``).

A *state* is a transition row: its three frames, speed, visibility label (the human seen in any of the
three frames: ``teacher_drake.cbf.perception.human_seen``, the rule the teacher keeps its row by) and the
human's image box in each frame (the image-space auxiliary target). Its
*samples* are the labelled commands at that state: the logged u_nom and, with
augmentation, the extra candidates (``ds.samples``). Batches hold whole states
with all of their samples, so each state's frames are encoded once per batch.

Validation holds out whole episodes (``split_episodes``), never rows of an
episode that is trained on. Reading is by blocks of consecutive rows (what a
chunked store reads fast); an epoch visits the blocks in a seeded order and
shuffles states inside a buffer of several blocks.
"""

from __future__ import annotations

import hashlib
from collections.abc import Iterator, Sequence
from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class SourceFilter:
    """Which episodes to use: (nominal, rollout) pairs; rollout None matches every rollout type."""

    entries: tuple[tuple[str, str | None], ...] = ()

    @classmethod
    def parse(cls, text: str | None) -> SourceFilter:
        """'il:nominal,expert' -> IL's nominal rollouts and every expert rollout; None or '' -> everything."""
        if not text:
            return cls()
        entries = []
        for part in text.split(","):
            part = part.strip()
            if not part:
                continue
            nominal, _, rollout = part.partition(":")
            if not nominal:
                raise ValueError(f"--sources entry {part!r} has no nominal name (expected NOMINAL[:ROLLOUT])")
            entries.append((nominal, rollout or None))
        return cls(tuple(entries))

    def keeps(self, episode: dict) -> bool:
        """True when ``episode`` (a ``ds.episodes`` dict) is selected."""
        if not self.entries:
            return True
        return any(str(episode["nominal"]) == n and (r is None or str(episode["rollout"]) == r) for n, r in self.entries)


def _episode_draw(seed: int, episode: dict) -> float:
    """A uniform number in [0, 1) fixed by (seed, the episode's trial): the same episode draws the same
    number however many episodes the dataset holds, so a dataset that grows keeps its split."""
    key = f"{int(seed)}:{episode.get('trial_seed', '')}:{episode.get('trial_index', episode['index'])}"
    return int.from_bytes(hashlib.sha256(key.encode()).digest()[:8], "big") / 2.0**64


def split_episodes(episodes: Sequence[dict], val_fraction: float, seed: int) -> tuple[list[int], list[int]]:
    """(train, validation) episode indices: an episode is held out when its seeded draw is below
    ``val_fraction`` (``_episode_draw``), so the split of an episode never changes as collection adds more.

    Per (nominal, rollout) group of at least two episodes at least one is held out and one trained on
    (the lowest / highest draw), so every source is validated; if no group has two, the lowest draw
    overall is held out.
    """
    if not 0.0 < val_fraction < 1.0:
        raise ValueError(f"val_fraction must lie in (0, 1), got {val_fraction}")
    if len(episodes) < 2:
        raise ValueError(f"need at least 2 episodes to hold one out for validation, got {len(episodes)}: collect more episodes")
    draw = {int(e["index"]): _episode_draw(seed, e) for e in episodes}
    groups: dict[tuple[str, str], list[int]] = {}
    for e in episodes:
        groups.setdefault((str(e["nominal"]), str(e["rollout"])), []).append(int(e["index"]))
    val: set[int] = set()
    for members in groups.values():
        if len(members) < 2:
            continue
        ranked = sorted(members, key=lambda i: draw[i])
        held = {i for i in members if draw[i] < val_fraction} | {ranked[0]}
        held.discard(ranked[-1])
        val |= held
    if not val:
        val = {min(draw, key=draw.get)}
    train = sorted(i for i in draw if i not in val)
    return train, sorted(val)


def held_out_subsample(rows: Sequence[np.ndarray], states: int, run_states: int, seed: int) -> list[np.ndarray]:
    """A fixed seeded subset of about ``states`` of the held-out ``rows`` (sorted, per dataset), in runs of ``run_states``
    consecutive held-out rows (so the states of a run share frames, as training batches do); each dataset gives its
    share of ``states``. The draw depends on the rows, ``states``, ``run_states`` and ``seed`` only (the same set every
    epoch and on resume). ``states`` = 0, or at least all of them: every row."""
    total = sum(int(np.asarray(r).size) for r in rows)
    if states <= 0 or states >= total:
        return [np.sort(np.asarray(r, dtype=np.int64)) for r in rows]
    out = []
    for d, r in enumerate(rows):
        r = np.sort(np.asarray(r, dtype=np.int64))
        want = int(round(states * r.size / total))
        starts = np.arange(0, r.size, run_states)
        picked = np.random.default_rng([int(seed), d, 7919]).permutation(starts)[: -(-want // run_states)]
        keep = np.concatenate([np.arange(s, min(s + run_states, r.size)) for s in picked]) if picked.size else np.zeros(0, dtype=np.int64)
        out.append(r[np.sort(keep)])
    return out


def subsample_episodes(train: Sequence[int], fraction: float, seed: int) -> list[int]:
    """A seeded subset of ``fraction`` of the training episodes (at least one); nested for growing fractions."""
    if not 0.0 < fraction <= 1.0:
        raise ValueError(f"data fraction must lie in (0, 1], got {fraction}")
    order = np.random.default_rng([int(seed), 15485863]).permutation(np.asarray(sorted(train)))
    keep = max(1, int(round(fraction * len(order))))
    return sorted(order[:keep].tolist())


@dataclass
class StateBlock:
    """States and their samples in memory (one buffer or one batch)."""

    frames: np.ndarray
    """uint8 (B, 3, H, W, 3)."""
    speed: np.ndarray
    """float32 (B,), m/s."""
    visible: np.ndarray
    """bool (B,): the human seen at t-2D, t-D or t (``perception.human_seen`` of the stored ``human_visible``)."""
    rows: np.ndarray
    """int64 (B,) transition rows in their dataset."""
    dataset: np.ndarray
    """int64 (B,) index of the dataset each state comes from."""
    sample_state: np.ndarray
    """int64 (P,) position in this block of each sample's state (non-decreasing)."""
    u: np.ndarray
    """float32 (P, 2) candidate commands."""
    u_safe: np.ndarray
    """float32 (P, 2) teacher labels."""
    frame_rows: np.ndarray
    """int64 (B, 3) the stored frame row of each of a state's frames (t-2D, t-D, t): consecutive states share rows."""
    human_box: np.ndarray
    """float32 (B, 3, 4) the human's box (u_left, u_right, v_top, v_bottom) px in each frame t-2D, t-D, t; NaN where
    not visible, and everywhere in a version-1 dataset (which stored none)."""

    def __len__(self) -> int:
        return int(self.rows.shape[0])

    @property
    def n_samples(self) -> int:
        return int(self.u.shape[0])

    def take(self, order: np.ndarray) -> StateBlock:
        """The states at positions ``order`` with their samples, re-indexed (samples grouped by new position)."""
        order = np.asarray(order, dtype=np.int64)
        new_pos = np.full(len(self), -1, dtype=np.int64)
        new_pos[order] = np.arange(order.size)
        pos = new_pos[self.sample_state]
        keep = np.flatnonzero(pos >= 0)
        keep = keep[np.argsort(pos[keep], kind="stable")]
        return StateBlock(
            self.frames[order], self.speed[order], self.visible[order], self.rows[order], self.dataset[order],
            pos[keep], self.u[keep], self.u_safe[keep], self.frame_rows[order], self.human_box[order],
        )

    def batches(self, batch_states: int) -> Iterator[StateBlock]:
        """Consecutive batches of ``batch_states`` states (the last may be smaller)."""
        bounds = np.searchsorted(self.sample_state, np.arange(0, len(self) + batch_states, batch_states))
        for k, start in enumerate(range(0, len(self), batch_states)):
            stop = min(start + batch_states, len(self))
            lo, hi = bounds[k], bounds[k + 1]
            yield StateBlock(
                self.frames[start:stop], self.speed[start:stop], self.visible[start:stop], self.rows[start:stop],
                self.dataset[start:stop], self.sample_state[lo:hi] - start, self.u[lo:hi], self.u_safe[lo:hi], self.frame_rows[start:stop],
                self.human_box[start:stop],
            )


class FrameCache:
    """``ds`` with every stored frame held decoded in memory after its first ``history_frames`` call: an epoch then
    gathers its frames from RAM instead of decompressing the store's chunks again (a seventh of a lobby epoch here).
    Everything else is ``ds``'s own. ``frame_cache`` builds it within a memory budget."""

    def __init__(self, ds, quiet: bool = True) -> None:
        self.base = ds
        self.quiet = quiet
        self._frames: np.ndarray | None = None

    def __getattr__(self, name: str):
        return getattr(self.base, name)

    def history_frames(self, rows) -> np.ndarray:
        """uint8 (n, 3, H, W, 3) as ``ds.history_frames``, from memory."""
        if self._frames is None:
            from teacher_drake.progress import progress

            n = int(self.base.n_transitions)
            frames = np.empty((n, *self.base.image_shape, 3), dtype=np.uint8)
            step = 8192
            for start in progress(range(0, n, step), desc="frames into memory", quiet=self.quiet):
                frames[start:start + step] = self.base.read("frames", slice(start, min(start + step, n)))
            self._frames = frames
        return self._frames[np.asarray(self.base.read("history", rows), dtype=np.int64)]


def frame_bytes(ds) -> int:
    """Bytes of ``ds``'s frames decoded (uint8 n x H x W x 3)."""
    h, w = ds.image_shape
    return int(ds.n_transitions) * h * w * 3


def frame_cache(datasets: Sequence, budget_mb: float, quiet: bool = True) -> list:
    """``datasets`` with their frames held in memory (``FrameCache``) while their decoded frames fit ``budget_mb``
    MiB together, in order; the rest read from their stores as before. 0 = none held."""
    out, used = [], 0
    for ds in datasets:
        size = frame_bytes(ds)
        if budget_mb > 0 and used + size <= budget_mb * 2**20:
            out.append(FrameCache(ds, quiet=quiet))
            used += size
        else:
            out.append(ds)
    return out


def load_states(ds, rows: np.ndarray, *, augment: bool, dataset_index: int = 0) -> StateBlock:
    """The states at sorted transition ``rows`` of ``ds`` and their feasible samples.

    ``augment=False`` keeps only the logged command of each feasible transition
    (u_nom with its label); ``augment=True`` takes every sample ``ds.samples`` gives.
    States without a feasible sample stay (their frames still train the visibility head).
    """
    rows = np.sort(np.asarray(rows, dtype=np.int64))
    frames = ds.history_frames(rows)
    speed = ds.read("speed", rows).astype(np.float32)
    from teacher_drake.cbf.perception import human_seen

    visible = human_seen(ds.read("human_visible", rows)[:, 0])
    if augment:
        s = ds.samples(rows)
        state, u, u_safe = np.asarray(s["state"], dtype=np.int64), s["u"], s["u_safe"]
    else:
        feasible = ds.read("feasible", rows).astype(bool)
        state = rows[feasible]
        u = ds.read("u_nom", rows)[feasible]
        u_safe = ds.read("u_safe", rows)[feasible]
    pos = np.searchsorted(rows, state)
    if np.any(pos >= rows.size) or np.any(rows[np.minimum(pos, rows.size - 1)] != state):
        raise ValueError("dataset returned samples of states outside the requested rows")
    order = np.argsort(pos, kind="stable")
    u = np.asarray(u, dtype=np.float32)[order]
    u_safe = np.asarray(u_safe, dtype=np.float32)[order]
    if not (np.all(np.isfinite(u)) and np.all(np.isfinite(u_safe))):
        raise ValueError("dataset has non-finite feasible samples (u or u_safe): the store is corrupt; re-run dcbf augment")
    history = np.asarray(ds.read("history", rows), dtype=np.int64)
    if ds.schema_version >= 2:
        box = np.asarray(ds.read("human_box", history.reshape(-1))[:, 0], dtype=np.float32).reshape(rows.size, 3, 4)
    else:
        box = np.full((rows.size, 3, 4), np.nan, dtype=np.float32)
    return StateBlock(frames, speed, visible, rows, np.full(rows.size, dataset_index, dtype=np.int64), pos[order], u, u_safe, history, box)


def concat(blocks: Sequence[StateBlock]) -> StateBlock:
    """Blocks side by side (sample indices shifted)."""
    offsets = np.cumsum([0] + [len(b) for b in blocks[:-1]])
    return StateBlock(
        np.concatenate([b.frames for b in blocks]),
        np.concatenate([b.speed for b in blocks]),
        np.concatenate([b.visible for b in blocks]),
        np.concatenate([b.rows for b in blocks]),
        np.concatenate([b.dataset for b in blocks]),
        np.concatenate([b.sample_state + o for b, o in zip(blocks, offsets)]),
        np.concatenate([b.u for b in blocks]),
        np.concatenate([b.u_safe for b in blocks]),
        np.concatenate([b.frame_rows for b in blocks]),
        np.concatenate([b.human_box for b in blocks]),
    )


def episode_blocks(ds, episodes: Sequence[int], block_rows: int, dataset_index: int = 0) -> list[tuple[int, int, int]]:
    """(dataset index, start, stop) blocks of at most ``block_rows`` consecutive rows covering ``episodes``."""
    out = []
    for e in episodes:
        s = ds.episode_slice(int(e))
        for start in range(s.start, s.stop, block_rows):
            out.append((dataset_index, start, min(start + block_rows, s.stop)))
    return out


def run_order(n: int, run_states: int, rng: np.random.Generator) -> np.ndarray:
    """A permutation of positions 0..n-1 that shuffles runs of ``run_states`` consecutive positions (1: single positions)."""
    starts = np.arange(0, n, run_states)[rng.permutation(-(-n // run_states))]
    return np.concatenate([np.arange(s, min(s + run_states, n)) for s in starts]) if n else np.zeros(0, dtype=np.int64)


def frame_keys(block: StateBlock) -> np.ndarray:
    """(B, 3) int64 keys equal exactly where two states use the same stored frame (dataset, frame row)."""
    return block.dataset[:, None] * (1 << 40) + block.frame_rows


def stream(datasets: Sequence, blocks: Sequence[tuple[int, int, int]], *, buffer_blocks: int, rng: np.random.Generator | None, augment: bool,
           run_states: int = 1, start_buffer: int = 0) -> Iterator[StateBlock]:
    """Buffers of ``buffer_blocks`` blocks, in ``rng`` order, shuffled inside by runs of ``run_states`` consecutive
    states (1: single states; no shuffling when rng is None). A buffer holds its states in (dataset, row) order, so a
    run is consecutive control steps (only a run at an episode's end continues into the next episode), whose frames
    overlap: the states t..t+15 with stride D use 16 + 2D distinct frames, not 48 (``StudentNet.encode_shared``).

    ``start_buffer`` = j skips the first j buffers without reading them, drawing from ``rng`` what they would have
    drawn: the buffers from j on are those of the whole stream (a training epoch resumed mid-way)."""
    order = rng.permutation(len(blocks)) if rng is not None else np.arange(len(blocks))
    for j, k in enumerate(range(0, len(order), buffer_blocks)):
        parts = []
        chosen = [blocks[i] for i in order[k : k + buffer_blocks]]
        if j < start_buffer:
            if rng is not None:
                run_order(sum(stop - start for _, start, stop in chosen), run_states, rng)
            continue
        for d in sorted({c[0] for c in chosen}):
            rows = np.concatenate([np.arange(start, stop) for dd, start, stop in chosen if dd == d])
            parts.append(load_states(datasets[d], rows, augment=augment, dataset_index=d))
        buf = concat(parts)
        yield buf.take(run_order(len(buf), run_states, rng)) if rng is not None else buf
