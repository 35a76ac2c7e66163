"""Provenance of the files the package writes: content hashes and the package version that made them."""

from __future__ import annotations

import hashlib
from importlib import metadata
from pathlib import Path


def file_sha256(path: str | Path) -> str:
    """Hex SHA-256 of the file's bytes."""
    return hashlib.sha256(Path(path).read_bytes()).hexdigest()


def package_version() -> str:
    """The installed ``dcbf`` distribution's version ('unknown' when it is not installed, e.g. run from a source tree)."""
    try:
        return metadata.version("dcbf")
    except metadata.PackageNotFoundError:
        return "unknown"
