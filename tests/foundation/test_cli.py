"""The `dcbf` console script: every job is reachable, documented, and light to start."""

from __future__ import annotations

import importlib
import subprocess
import sys

import pytest

from dcbf import cli


def test_top_level_help_lists_every_command(capsys):
    with pytest.raises(SystemExit) as exit_info:
        cli.main(["--help"])
    assert exit_info.value.code == 0
    out = capsys.readouterr().out
    for name in cli.COMMANDS:
        assert name in out


@pytest.mark.parametrize("name", sorted(cli.COMMANDS))
def test_every_command_has_help_and_no_placeholder(name, capsys):
    module = importlib.import_module(cli.COMMANDS[name])
    assert module.HELP.strip(), f"{name} has no one-line help"
    with pytest.raises(SystemExit) as exit_info:
        cli.main([name, "--help"])
    assert exit_info.value.code == 0
    out = capsys.readouterr().out
    assert "not implemented" not in out.lower()
    assert f"dcbf {name}" in out


def test_no_command_prints_usage_and_fails(capsys):
    assert cli.main([]) == 2
    assert "usage: dcbf" in capsys.readouterr().out


def test_unknown_command_is_an_error():
    with pytest.raises(SystemExit) as exit_info:
        cli.main(["no-such-job"])
    assert exit_info.value.code == 2


def test_help_imports_no_heavy_library():
    """`dcbf --help` must not pay for Drake, torch, CasADi or Ray at start-up."""
    code = (
        "import sys; from dcbf import cli; cli.build_parser(); "
        "heavy = [m for m in ('pydrake', 'torch', 'casadi', 'ray', 'pycolmap', 'onnxruntime') if m in sys.modules]; "
        "print(','.join(heavy))"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout.strip()
    assert out == "", f"imported at start-up: {out}"
