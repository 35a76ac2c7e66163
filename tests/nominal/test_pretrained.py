"""Shipped IL/SAC policies: a fresh checkout evaluates il and rl without training; manifest checks; load order; shipping."""

import json
import shutil
from dataclasses import replace

import numpy as np
import pytest
import torch

from dcbf.cli import main
from teacher_drake.nominal import files
from teacher_drake.provenance import file_sha256
from teacher_drake.nominal.files import FORMAT, KINDS, MANIFEST, read_manifest, read_policy_file, save_policy_file, ship_policy_file
from teacher_drake.nominal.il import ILConfig
from teacher_drake.nominal.registry import load_nominal, nominal_provenance, policy_file
from teacher_drake.nominal.rl import RLConfig
from teacher_drake.world.scenarios import sample_trial
from teacher_drake.world.scene import BUILTIN_DIR, builtin_scenes

SCENE = "lobby"  # the built-in scene of the conftest fixtures
SMALL_RL = RLConfig(width=8, features=16, net_arch=(32,))


@pytest.fixture
def shipped_dir(tmp_path, monkeypatch, tiny_il_file):
    """A package-like pretrained folder holding the tiny IL policy as il-lobby.pt; the working directory is an empty one (no runs/)."""
    folder = tmp_path / "pretrained"
    ship_policy_file(tiny_il_file, folder, wall_s=1.0)
    monkeypatch.setattr(files, "PRETRAINED_DIR", folder)
    work = tmp_path / "work"
    work.mkdir()
    monkeypatch.chdir(work)
    return folder


def _rewrite_manifest(folder, name, **entry):
    manifest = json.loads((folder / MANIFEST).read_text())
    manifest["files"][name].update(entry)
    (folder / MANIFEST).write_text(json.dumps(manifest))


@pytest.mark.parametrize("scene", builtin_scenes())
def test_pretrained_fresh_checkout_evaluates_every_nominal_without_training(scene, tmp_path, monkeypatch):
    """What `dcbf eval --scene S --nominal expert,il,rl,forward --trials 1` runs, with episodes cut at 5 s to stay fast."""
    from dcbf.evaluation.closed_loop import evaluate, write_json
    from teacher_drake.world.simulation import WorldConfig

    monkeypatch.chdir(tmp_path)  # a fresh checkout: no runs/ folder
    results = evaluate(scene, ["expert", "il", "rl", "forward"], trials=1, num_workers=1, world_config=WorldConfig(time_limit_s=5.0), quiet=True)
    out = write_json(results, tmp_path / "eval.json")
    assert not (tmp_path / "runs").exists()
    pairs = {pair["nominal"]: pair for pair in json.loads(out.read_text())}
    assert sorted(pairs) == ["expert", "forward", "il", "rl"]
    manifest = read_manifest()["files"]
    for kind in KINDS:
        record = pairs[kind]["nominal_file"]
        assert record["source"] == "shipped" and record["file"] == str(files.PRETRAINED_DIR / f"{kind}-{scene}.pt")
        assert record["sha256"] == manifest[f"{kind}-{scene}.pt"]["sha256"] == file_sha256(record["file"])
        assert pairs[kind]["per_trial"][0]["steps"] > 0
    assert pairs["expert"]["nominal_file"] is None and pairs["forward"]["nominal_file"] is None
    assert {"scene", "nominal", "filter", "trials", "seed", "SR", "CFR", "margin_m", "T_s", "S", "D", "TO", "per_trial"} <= set(pairs["il"])


def test_pretrained_manifest_lists_every_shipped_policy_small_and_with_its_training_record():
    manifest = read_manifest()
    expected = {f"{kind}-{scene}.pt" for kind in KINDS for scene in builtin_scenes()}
    assert set(manifest["files"]) == expected
    for name, entry in manifest["files"].items():
        path = files.PRETRAINED_DIR / name
        assert entry["sha256"] == file_sha256(path) and entry["bytes"] == path.stat().st_size < 1_000_000
        record = read_policy_file(path)
        assert (record["format"], record["kind"], record["scene"]) == (entry["format"], entry["kind"], entry["scene"]) == (FORMAT, *name[:-3].split("-"))
        training = entry["training"]
        assert training["seed"] == record["config"]["seed"] and training["wall_s"] > 0 and training["package_version"]
        assert training["budget"] == record["config"]["expert_episodes" if record["kind"] == "il" else "timesteps"]
        if record["kind"] == "rl":
            assert all(key.startswith("actor.") for key in record["weights"])  # no critics in a shipped SAC file
            assert training["kept_step"] in [h["step"] for h in training["validation"]]


def test_pretrained_load_order_is_explicit_path_then_runs_file_then_shipped(shipped_dir, lobby_world, tiny_il_file):
    shipped = shipped_dir / f"il-{SCENE}.pt"
    assert policy_file("il", SCENE) == shipped
    assert nominal_provenance("il", SCENE) == {"file": str(shipped), "sha256": file_sha256(shipped), "source": "shipped"}
    assert load_nominal("il", lobby_world).name == "il"
    # a policy the user trained in runs/ comes first
    record = read_policy_file(tiny_il_file)
    runs_file = save_policy_file(files.default_path("il", SCENE), **{k: record[k] for k in ("kind", "scene", "config", "weights")}, image_shape=(40, 80), training={"mine": 1})
    assert file_sha256(runs_file) != file_sha256(shipped)
    assert nominal_provenance("il", SCENE) == {"file": str(runs_file), "sha256": file_sha256(runs_file), "source": "runs"}
    shipped.write_bytes(b"corrupt")  # the shipped file is not even looked at then
    assert load_nominal("il", lobby_world).name == "il"
    # an explicit path comes before both
    assert nominal_provenance(str(tiny_il_file), SCENE) == {"file": str(tiny_il_file), "sha256": file_sha256(tiny_il_file), "source": "path"}
    assert nominal_provenance("expert", SCENE) is None and nominal_provenance("forward", SCENE) is None


def test_pretrained_policies_serve_only_the_builtin_scene_of_that_name(shipped_dir):
    # a user's scene folder that happens to be named like a built-in one is not the built-in scene
    shutil.copytree(BUILTIN_DIR / SCENE, "copy")
    assert policy_file("il", str(BUILTIN_DIR / SCENE)) == shipped_dir / f"il-{SCENE}.pt"
    with pytest.raises(ValueError, match="shipped for the built-in scenes only"):
        policy_file("il", "copy")
    with pytest.raises(ValueError, match=rf"ships none for it; train it with `dcbf train-nominal rl --scene {SCENE}`"):
        policy_file("rl", SCENE)


def test_pretrained_file_with_a_mismatched_hash_or_format_is_refused(shipped_dir, lobby_world):
    name = f"il-{SCENE}.pt"
    path = shipped_dir / name
    good = path.read_bytes()
    tampered = bytearray(good)
    tampered[len(good) // 2] ^= 0xFF
    path.write_bytes(bytes(tampered))
    with pytest.raises(ValueError, match=r"SHA-256 .* does not match the manifest's .*reinstall the package"):
        load_nominal("il", lobby_world)
    path.write_bytes(good)
    _rewrite_manifest(shipped_dir, name, format="dcbf-nominal-1")
    with pytest.raises(ValueError, match="the manifest records format 'dcbf-nominal-1', this package reads 'dcbf-nominal-2'"):
        load_nominal("il", lobby_world)
    # a foreign file whose hash the manifest agrees with is still no policy
    path.write_bytes(b"not a policy")
    _rewrite_manifest(shipped_dir, name, format=FORMAT, sha256=file_sha256(path))
    with pytest.raises(ValueError, match="not a trained nominal policy file"):
        load_nominal("il", lobby_world)
    (shipped_dir / MANIFEST).write_text("{not json")
    with pytest.raises(ValueError, match="not a JSON manifest"):
        load_nominal("il", lobby_world)
    path.unlink()
    (shipped_dir / MANIFEST).write_text(json.dumps({"format": files.MANIFEST_FORMAT, "files": {name: {"format": FORMAT, "sha256": "0"}}}))
    with pytest.raises(ValueError, match="listed in .* but missing"):
        load_nominal("il", lobby_world)


def test_pretrained_eval_command_refuses_a_tampered_shipped_file(shipped_dir, capsys):
    path = shipped_dir / f"il-{SCENE}.pt"
    path.write_bytes(path.read_bytes()[:-1])
    assert main(["eval", "--scene", SCENE, "--nominal", "il", "--trials", "1", "--workers", "1", "--quiet"]) == 2
    assert "does not match the manifest" in capsys.readouterr().err


def test_pretrained_shipping_a_whole_sac_policy_keeps_the_actor_only_and_acts_the_same(tmp_path, lobby_world):
    from stable_baselines3.sac.policies import MultiInputPolicy

    from teacher_drake.config import to_dict
    from teacher_drake.nominal.rl import _policy_kwargs, _spaces

    torch.manual_seed(3)
    whole = MultiInputPolicy(*_spaces((40, 80)), lambda _: 1e-3, **_policy_kwargs(SMALL_RL)).state_dict()
    assert any(key.startswith("critic") for key in whole)
    source = save_policy_file(tmp_path / "rl.pt", kind="rl", scene=SCENE, config=to_dict(SMALL_RL), image_shape=(40, 80), weights=whole, training={"wall_s": 2.0})
    shipped = ship_policy_file(source, tmp_path / "pretrained")
    assert all(key.startswith("actor.") for key in read_policy_file(shipped)["weights"])
    assert shipped.stat().st_size < 0.5 * source.stat().st_size
    trial = sample_trial(SCENE, 0, 0)
    obs = lobby_world.reset(trial)
    actions = []
    for path in (source, shipped):
        policy = load_nominal(str(path), lobby_world)
        policy.reset(trial)
        actions.append(policy.act(obs))
    np.testing.assert_array_equal(actions[0], actions[1])
    assert np.abs(actions[0]).max() > 0


def test_pretrained_sac_training_writes_the_actor_only(tiny_rl_file):
    assert all(key.startswith("actor.") for key in read_policy_file(tiny_rl_file)["weights"])


def test_pretrained_ship_command_records_hash_wall_time_and_refuses_what_it_cannot_ship(tmp_path, monkeypatch, capsys):
    folder = tmp_path / "pretrained"
    monkeypatch.setattr(files, "PRETRAINED_DIR", folder)
    out = tmp_path / "il.pt"
    argv = ["train-nominal", "il", "--scene", SCENE, "--budget", "1", "--dagger-iterations", "0", "--epochs", "1", "--out", str(out), "--quiet", "--ship"]
    assert main(argv) == 0
    assert f"shipped {folder / f'il-{SCENE}.pt'}" in capsys.readouterr().out
    entry = read_manifest(folder)["files"][f"il-{SCENE}.pt"]
    assert entry["sha256"] == file_sha256(folder / f"il-{SCENE}.pt") == file_sha256(out)  # an IL file is shipped byte for byte
    training = entry["training"]
    assert training["wall_s"] == read_policy_file(out)["training"]["wall_s"] > 0 and training["budget"] == 1
    assert training["command"] is None  # --dagger-iterations and --epochs are not in the recorded command line
    # a file this command did not train needs its wall time; only built-in scenes are shipped
    record = read_policy_file(out)
    bare = save_policy_file(tmp_path / "bare.pt", **{k: record[k] for k in ("kind", "scene", "config", "weights")}, image_shape=(40, 80))
    assert main(["train-nominal", "il", "--scene", SCENE, "--ship-only", "--out", str(bare)]) == 2
    assert "give it with --wall-s" in capsys.readouterr().err
    assert main(["train-nominal", "il", "--scene", SCENE, "--ship-only", "--out", str(bare), "--wall-s", "7.5"]) == 0
    assert read_manifest(folder)["files"][f"il-{SCENE}.pt"]["training"]["wall_s"] == 7.5
    assert main(["train-nominal", "rl", "--scene", SCENE, "--ship-only", "--out", str(bare), "--wall-s", "1"]) == 2
    assert "not 'rl'" in capsys.readouterr().err
    assert main(["train-nominal", "il", "--scene", str(BUILTIN_DIR / SCENE), "--ship"]) == 2
    assert "built-in scenes only" in capsys.readouterr().err


@pytest.mark.parametrize("kind, config", [("il", ILConfig()), ("il", ILConfig(expert_episodes=6, dagger_episodes=3, seed=2)), ("rl", RLConfig(timesteps=12_500))])
def test_pretrained_recorded_command_reproduces_the_config(kind, config):
    from dcbf.cli import build_parser
    from dcbf.commands.train_nominal import _config, reproducing_command
    from teacher_drake.config import to_dict

    record = {"kind": kind, "scene": SCENE, "config": to_dict(config)}
    command = reproducing_command(record)
    assert command.startswith(f"dcbf train-nominal {kind} --scene {SCENE} --budget ")
    assert to_dict(_config(build_parser().parse_args(command.split()[1:]))) == record["config"]
    assert reproducing_command({**record, "config": to_dict(replace(config, learning_rate=0.123))}) is None
