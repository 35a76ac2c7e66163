"""Seeded procedural textures (pure numpy): the patterns the built-in scenes and the human wear.

Each generator returns uint8 (S, S, 3) RGB, tileable where it matters, fully
determined by its arguments and ``seed``. The patterns differ in structure
(bricks, planks, tiles, stripes, noise, book spines) as well as colour, so a
CNN has to look at the image rather than at mean colour.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

RGB = tuple[float, float, float]


def _to_uint8(img: np.ndarray) -> np.ndarray:
    return (np.clip(img, 0.0, 1.0) * 255.0 + 0.5).astype(np.uint8)


def _value_noise(rng: np.random.Generator, size: int, cells: int) -> np.ndarray:
    """Tileable smooth noise in [0, 1], (size, size), ``cells`` lattice cells per side."""
    lattice = rng.random((cells, cells))
    t = np.arange(size) * cells / size
    i0 = np.floor(t).astype(int)
    f = t - i0
    f = f * f * (3.0 - 2.0 * f)
    i1 = (i0 + 1) % cells
    rows0 = lattice[i0][:, i0] * (1 - f)[None, :] + lattice[i0][:, i1] * f[None, :]
    rows1 = lattice[i1][:, i0] * (1 - f)[None, :] + lattice[i1][:, i1] * f[None, :]
    return rows0 * (1 - f)[:, None] + rows1 * f[:, None]


def noise(seed: int, color: RGB, size: int = 64, contrast: float = 0.35) -> np.ndarray:
    """Multi-scale blotchy noise around ``color`` (concrete, soil, fabric)."""
    rng = np.random.default_rng(seed)
    n = sum(_value_noise(rng, size, c) / k for k, c in ((1, 4), (2, 8), (4, 16)))
    n = (n - n.mean()) / (np.ptp(n) + 1e-9)
    grain = rng.normal(0.0, 0.04, (size, size))
    shade = 1.0 + contrast * n + grain
    return _to_uint8(np.asarray(color)[None, None, :] * shade[:, :, None])


def bricks(seed: int, color: RGB, mortar: RGB = (0.85, 0.85, 0.8), size: int = 64, rows: int = 4) -> np.ndarray:
    """Running-bond bricks, each brick's tone varied."""
    rng = np.random.default_rng(seed)
    img = np.empty((size, size, 3))
    img[:] = mortar
    h = size // rows
    w = size // 2
    for r in range(rows):
        offset = (w // 2) * (r % 2)
        for c in range(-1, 3):
            x0 = c * w + offset + 1
            tone = np.asarray(color) * rng.uniform(0.75, 1.2)
            xs = np.arange(x0, x0 + w - 2) % size
            img[r * h + 1 : (r + 1) * h - 1][:, xs] = tone
    img *= (1.0 + rng.normal(0.0, 0.05, (size, size)))[:, :, None]
    return _to_uint8(img)


def planks(seed: int, color: RGB, size: int = 64, boards: int = 4) -> np.ndarray:
    """Wood boards with grain along x."""
    rng = np.random.default_rng(seed)
    y = np.arange(size)
    x = np.arange(size)
    img = np.empty((size, size, 3))
    h = size // boards
    for b in range(boards):
        tone = rng.uniform(0.8, 1.15)
        phase = rng.uniform(0, 2 * np.pi)
        grain = 0.08 * np.sin(2 * np.pi * (y[b * h : (b + 1) * h, None] * 0.7 + 0.05 * x[None, :]) + phase)
        img[b * h : (b + 1) * h] = np.asarray(color)[None, None, :] * (tone + grain)[:, :, None]
        img[b * h] *= 0.6
    return _to_uint8(img)


def tiles(seed: int, color: RGB, grout: RGB = (0.3, 0.3, 0.3), size: int = 64, n: int = 2, checker: float = 0.15) -> np.ndarray:
    """Square floor tiles, alternate tiles lighter, thin grout lines."""
    rng = np.random.default_rng(seed)
    idx = (np.arange(size) * n) // size
    parity = (idx[:, None] + idx[None, :]) % 2
    img = np.asarray(color)[None, None, :] * (1.0 + checker * (2 * parity - 1))[:, :, None]
    img = img * (1.0 + rng.normal(0.0, 0.03, (size, size)))[:, :, None]
    edge = (np.arange(size) % (size // n)) == 0
    img[edge, :] = grout
    img[:, edge] = grout
    return _to_uint8(img)


def stripes(seed: int, color_a: RGB, color_b: RGB, size: int = 64, period: int = 8, vertical: bool = False) -> np.ndarray:
    """Two-colour stripes (clothing, signage), slightly noisy."""
    rng = np.random.default_rng(seed)
    band = (np.arange(size) // (period // 2)) % 2
    mask = band[None, :] if vertical else band[:, None]
    mask = np.broadcast_to(mask, (size, size))
    img = np.where(mask[:, :, None] == 1, np.asarray(color_a), np.asarray(color_b))
    img = img * (1.0 + rng.normal(0.0, 0.04, (size, size)))[:, :, None]
    return _to_uint8(img)


def book_spines(seed: int, size: int = 64, shelves: int = 2) -> np.ndarray:
    """Shelf front: rows of book spines of random width, height and colour on a dark board."""
    rng = np.random.default_rng(seed)
    img = np.full((size, size, 3), 0.25)
    h = size // shelves
    for s in range(shelves):
        x = 0
        while x < size:
            w = int(rng.integers(2, 6))
            top = s * h + int(rng.integers(2, h // 3))
            img[top : (s + 1) * h - 2, x : x + w - 1] = rng.uniform(0.15, 0.9, 3)
            x += w
        img[(s + 1) * h - 2 : (s + 1) * h] = (0.35, 0.22, 0.12)
    return _to_uint8(img)


def foliage(seed: int, size: int = 64) -> np.ndarray:
    """Green leafy noise (planters, hedges)."""
    rng = np.random.default_rng(seed)
    n = _value_noise(rng, size, 16) + 0.5 * _value_noise(rng, size, 32)
    n = (n - n.min()) / (np.ptp(n) + 1e-9)
    img = np.stack([0.15 + 0.25 * n, 0.35 + 0.4 * n, 0.1 + 0.15 * n], axis=-1)
    return _to_uint8(img)


PATTERNS: dict[str, Callable[..., np.ndarray]] = {
    "noise": noise,
    "bricks": bricks,
    "planks": planks,
    "tiles": tiles,
    "stripes": stripes,
    "book_spines": book_spines,
    "foliage": foliage,
}
"""Generators by name, for scene builders."""
