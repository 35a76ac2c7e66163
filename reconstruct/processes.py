"""Run a function on several inputs at once, each in a fresh Python process (``python -m reconstruct.processes``).

Fresh processes, not multiprocessing's spawn: spawn imports the caller's main script again in every child, so a script
that calls the pipeline without an ``if __name__ == "__main__":`` guard would run itself again there. Here each child
imports only the named function's module (with the parent's ``sys.path``), reads its arguments from a pickle file and
writes its result to another.
"""

from __future__ import annotations

import importlib
import os
import pickle
import subprocess
import sys
import tempfile
from pathlib import Path


class Running:
    """``function`` ('module:name', importable) called on each tuple of ``arguments``, each in its own fresh process,
    started at construction; :meth:`results` waits for them."""

    def __init__(self, function: str, arguments: list[tuple]) -> None:
        self.function = function
        self._tmp = tempfile.TemporaryDirectory(prefix="reconstruct-")
        env = {**os.environ, "PYTHONPATH": os.pathsep.join(p for p in sys.path if p)}
        self._children = []
        for k, args in enumerate(arguments):
            task, result, log = (Path(self._tmp.name) / f"{kind}{k}" for kind in ("task", "result", "log"))
            task.write_bytes(pickle.dumps((function, args), protocol=pickle.HIGHEST_PROTOCOL))
            with open(log, "wb") as out:
                child = subprocess.Popen([sys.executable, "-m", "reconstruct.processes", str(task), str(result)], env=env, stdout=out, stderr=out)
            self._children.append((child, result, log))

    def results(self) -> list:
        """The results in the order of the arguments; RuntimeError with a failed child's error output's end."""
        try:
            out = []
            for child, result, log in self._children:
                code = child.wait()
                if code != 0:
                    raise RuntimeError(f"{self.function} failed in its process (exit {code}):\n{log.read_text(errors='replace')[-2000:]}")
                out.append(pickle.loads(result.read_bytes()))
            return out
        finally:
            self.stop()

    def stop(self) -> None:
        """End the children still running and remove their files."""
        for child, _, _ in self._children:
            if child.poll() is None:
                child.kill()
                child.wait()
        self._tmp.cleanup()


def run_each(function: str, arguments: list[tuple]) -> list:
    """``function`` on each tuple of ``arguments``, all at once in as many fresh processes; the results in order."""
    return Running(function, arguments).results()


def _main(task: str, result: str) -> None:
    function, args = pickle.loads(Path(task).read_bytes())
    module, name = function.split(":")
    value = getattr(importlib.import_module(module), name)(*args)
    Path(result).write_bytes(pickle.dumps(value, protocol=pickle.HIGHEST_PROTOCOL))


if __name__ == "__main__":
    _main(*sys.argv[1:3])
