"""reconstruct.processes runs a function in fresh processes: results in order, a child's error surfaces with its
message, and a caller's script without a main guard is not run again in the children (as multiprocessing's spawn does)."""

import subprocess
import sys

import pytest

from reconstruct.processes import run_each


def test_results_come_back_in_the_order_of_the_arguments():
    assert run_each("posixpath:join", [("a", "b"), ("c", "d"), ("e", "f")]) == ["a/b", "c/d", "e/f"]


def test_a_failing_child_raises_with_its_error():
    with pytest.raises(RuntimeError, match="(?s)math:sqrt failed in its process.*math domain error"):
        run_each("math:sqrt", [(4.0,), (-1.0,)])


def test_a_script_without_a_main_guard_runs_once(tmp_path):
    runs = tmp_path / "runs.txt"
    script = tmp_path / "script.py"
    script.write_text(f"from reconstruct.processes import run_each\nopen({str(runs)!r}, 'a').write('ran\\n')\nprint(run_each('posixpath:join', [('a', 'b'), ('c', 'd')]))\n")
    out = subprocess.run([sys.executable, str(script)], capture_output=True, text=True, timeout=120, env={"PYTHONPATH": ":".join(p for p in sys.path if p)})
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip() == "['a/b', 'c/d']"
    assert runs.read_text() == "ran\n"
