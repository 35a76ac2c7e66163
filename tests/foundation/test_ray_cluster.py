"""`dcbf collect` and `dcbf eval` through `--address` on a Ray head the test starts on 127.0.0.1, as a user's cluster runs them.

The head (``ray start --head --block``, 2 CPUs, its own temp dir) runs in its own process group and
is stopped by signalling that group, never by ``ray stop`` (which would end every Ray on the machine).
About a minute: collection and evaluation run twice each, so it is in the expensive tier.
Its workers import ``teacher_drake`` from the PYTHONPATH the head was started with.
"""

from __future__ import annotations

import json
import os
import shutil
import signal
import socket
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import pytest

from dcbf.cli import main
from teacher_drake.dataset.store import open_dataset, step_schema

ROOT = Path(__file__).resolve().parents[2]


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


@pytest.fixture(scope="module")
def ray_head():
    """Address of a 2-CPU Ray head on 127.0.0.1, stopped (its whole process group) after the module."""
    port = _free_port()
    temp = tempfile.mkdtemp(prefix="/tmp/rayt")  # short: Ray's socket paths must stay under 108 characters
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(ROOT), os.environ.get("PYTHONPATH", "")]).rstrip(os.pathsep)}
    ray = str(Path(sys.executable).with_name("ray"))
    head = subprocess.Popen(
        [ray, "start", "--head", "--block", "--node-ip-address", "127.0.0.1", "--port", str(port), "--num-cpus", "2",
         "--include-dashboard", "false", "--temp-dir", temp, "--disable-usage-stats"],
        env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True,
    )
    address = f"127.0.0.1:{port}"
    try:
        deadline = time.monotonic() + 120
        while time.monotonic() < deadline and head.poll() is None:
            with socket.socket() as s:
                if s.connect_ex(("127.0.0.1", port)) == 0:
                    break
            time.sleep(0.5)
        assert head.poll() is None, "ray start --head exited"
        time.sleep(3.0)  # the raylet registers after the GCS port opens
        yield address
    finally:
        for sig, wait in ((signal.SIGINT, 5), (signal.SIGKILL, 5)):  # --block shuts its processes down on Ctrl-C
            try:
                os.killpg(head.pid, sig)
            except ProcessLookupError:
                break
            try:
                head.wait(timeout=wait)
            except subprocess.TimeoutExpired:
                pass
        try:
            os.killpg(head.pid, signal.SIGKILL)  # anything of the group still running
        except ProcessLookupError:
            pass
        shutil.rmtree(temp, ignore_errors=True)


@pytest.mark.expensive
def test_collect_and_eval_on_a_ray_head_equal_the_local_run(ray_head, tmp_path, capsys):
    collect = ["collect", "--scene", "lobby", "--nominal", "expert,forward", "--episodes", "1", "--seed", "13", "--quiet"]
    assert main(collect + ["--out", str(tmp_path / "local"), "--workers", "1"]) == 0
    assert main(collect + ["--out", str(tmp_path / "cluster"), "--workers", "2", "--address", ray_head]) == 0
    a, b = open_dataset(tmp_path / "local"), open_dataset(tmp_path / "cluster")
    assert a.n_episodes == b.n_episodes == 4 and a.episodes == b.episodes and a.config_hash == b.config_hash
    for name in step_schema(*a.image_shape, int(a.meta["n_rays"])):
        np.testing.assert_array_equal(a.read(name, slice(None)), b.read(name, slice(None)), err_msg=name)

    evaluate = ["eval", "--scene", "lobby", "--nominal", "forward,expert", "--filter", "none,teacher", "--trials", "2", "--seed", "4", "--quiet"]
    assert main(evaluate + ["--json", str(tmp_path / "local.json"), "--workers", "1"]) == 0
    assert main(evaluate + ["--json", str(tmp_path / "cluster.json"), "--workers", "2", "--address", ray_head]) == 0
    capsys.readouterr()
    local, cluster = (json.loads((tmp_path / f"{k}.json").read_text()) for k in ("local", "cluster"))
    assert cluster == local
    # And they ran on the head: it has seen the two drivers (collect, eval), and now this one.
    import ray
    from ray._private.state import jobs

    ray.init(address=ray_head, log_to_driver=False)
    try:
        assert len(jobs()) == 3
    finally:
        ray.shutdown()
