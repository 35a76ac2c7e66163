"""Fixtures of the runtime tests: probe filter files (``runtime_probe``) in a temporary folder."""

from __future__ import annotations

import onnx
import pytest
from runtime_probe import probe_model


@pytest.fixture
def probe_file(tmp_path):
    path = tmp_path / "probe.onnx"
    onnx.save(probe_model(), str(path))
    return path


@pytest.fixture
def write_probe(tmp_path):
    """Write a probe variant: write_probe(name, **probe_model kwargs) -> path."""

    def write(name: str, **kwargs):
        path = tmp_path / name
        onnx.save(probe_model(**kwargs), str(path))
        return path

    return write
