"""Strict config loading: mistyped keys fail loudly, lists become tuples, round trips are exact."""

from __future__ import annotations

from dataclasses import dataclass, field

import pytest

from teacher_drake.config import ConfigError, from_dict, load_yaml, save_yaml


@dataclass(frozen=True)
class Inner:
    gain: float = 1.0
    bounds: tuple[float, float] = (-1.0, 1.0)


@dataclass(frozen=True)
class Outer:
    name: str
    inner: Inner = field(default_factory=Inner)
    points: tuple[tuple[float, float], ...] = ()


def test_unknown_key_is_an_error_that_names_the_key():
    with pytest.raises(ConfigError, match="gian"):
        from_dict(Outer, {"name": "a", "inner": {"gian": 2.0}})


def test_wrong_type_is_an_error():
    with pytest.raises(ConfigError):
        from_dict(Outer, {"name": "a", "inner": {"gain": "fast"}})


def test_non_mapping_is_an_error():
    with pytest.raises(ConfigError, match="expected a mapping"):
        from_dict(Outer, [1, 2])  # type: ignore[arg-type]


def test_lists_become_tuples_and_result_is_frozen():
    cfg = from_dict(Outer, {"name": "a", "points": [[0, 1], [2, 3]], "inner": {"bounds": [-2, 2]}})
    assert cfg.points == ((0, 1), (2, 3))
    assert cfg.inner.bounds == (-2, 2)
    with pytest.raises(AttributeError):
        cfg.name = "b"  # type: ignore[misc]


def test_yaml_round_trip(tmp_path):
    cfg = Outer(name="x", inner=Inner(gain=0.5, bounds=(-3.0, 4.0)), points=((1.0, 2.0),))
    path = save_yaml(cfg, tmp_path / "sub" / "c.yaml")
    assert load_yaml(Outer, path) == cfg


def test_missing_and_invalid_files(tmp_path):
    with pytest.raises(ConfigError, match="no such file"):
        load_yaml(Outer, tmp_path / "missing.yaml")
    bad = tmp_path / "bad.yaml"
    bad.write_text("name: [unclosed")
    with pytest.raises(ConfigError, match="not valid YAML"):
        load_yaml(Outer, bad)


def test_realisable_box_hand_values():
    """RobotLimits.action_box at T = 0.1 s: at rest no braking is realisable, near v_max no speeding up."""
    import numpy as np

    from teacher_drake.limits import RobotLimits

    lo, hi = RobotLimits().action_box(np.array([0.0, 0.1, 0.5, 0.95, 1.0, 1.3, -0.2]), 0.1)
    np.testing.assert_allclose(lo[:, 0], [0.0, -1.0, -2.0, -2.0, -2.0, -2.0, 0.0])
    np.testing.assert_allclose(hi[:, 0], [1.0, 1.0, 1.0, 0.5, 0.0, 0.0, 1.0])
    np.testing.assert_allclose(lo[:, 1], -1.5)
    np.testing.assert_allclose(hi[:, 1], 1.5)
    with pytest.raises(ValueError, match="control period"):
        RobotLimits().action_box(np.zeros(1), 0.0)
