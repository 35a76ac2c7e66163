"""The `dcbf reconstruct` command: flags map onto the config, configs are strict, import stays light."""

import argparse
import subprocess
import sys

import pytest

from dcbf.commands import reconstruct as command
from teacher_drake.config import ConfigError


def parse(argv):
    parser = argparse.ArgumentParser()
    command.add_arguments(parser)
    return parser.parse_args(argv)


def test_flags_override_the_config(tmp_path):
    config = tmp_path / "c.yaml"
    config.write_text("sfm:\n  overlap: 3\nscale:\n  camera_height_m: 1.1\n")
    args = parse(["walk.mp4", "--out", "o", "--config", str(config), "--aruco-size", "0.15", "--aruco-dict", "DICT_6X6_250",
                  "--known-distance", "12:1,2,3,4,0.5", "--frames", "60"])
    conf = command.build_config(args)
    assert conf.sfm.overlap == 3 and conf.scale.camera_height_m == 1.1  # from the file
    assert (conf.scale.aruco_size_m, conf.scale.aruco_dict, conf.scale.known_distance) == (0.15, "DICT_6X6_250", "12:1,2,3,4,0.5")
    assert conf.frames.num_frames == 60 and conf.scene_name == "walk"
    assert conf.quality.accept_low_quality is False
    assert command.build_config(parse(["walk.mp4", "--out", "o", "--accept-low-quality"])).quality.accept_low_quality is True


def test_unknown_config_key_and_bad_known_distance_fail_early(tmp_path):
    config = tmp_path / "c.yaml"
    config.write_text("sfm:\n  overlapp: 3\n")
    with pytest.raises(ConfigError, match="overlapp"):
        command.build_config(parse(["v.mp4", "--out", "o", "--config", str(config)]))
    with pytest.raises(ValueError, match="FRAME:X1,Y1,X2,Y2,METRES"):
        command.build_config(parse(["v.mp4", "--out", "o", "--known-distance", "3:1,2"]))


def test_importing_the_command_loads_nothing_heavy():
    code = "import sys, dcbf.commands.reconstruct; print(sorted(m for m in ('cv2', 'pycolmap', 'pydrake', 'numpy', 'scipy') if m in sys.modules))"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout.strip()
    assert out == "[]"
