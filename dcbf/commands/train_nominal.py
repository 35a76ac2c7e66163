"""Train a learned nominal navigation policy in one scene and save it as a policy file.

  il  behaviour cloning of the privileged expert from RGB, with DAgger rounds
  rl  Soft Actor-Critic (stable-baselines3) on the world as a Gymnasium env, acting at 5 Hz,
      its replay buffer seeded with expert demonstrations

The file (weights + the config that made them + the training wall time) is loaded by
`dcbf eval --nominal PATH`, or by the bare name `il`/`rl` when written to the default
runs/nominal/{kind}-{scene}.pt (that file comes before the policy shipped with the package).

--ship also copies the result into the package (teacher_drake/nominal/pretrained/, SAC:
actor and features extractor only) and records its SHA-256 and training record in the
manifest there; --ship-only does that for an existing file (--out) without training:

  dcbf train-nominal rl --scene lobby --budget 12500 --ship
  dcbf train-nominal il --scene lobby --ship-only            # ships runs/nominal/il-lobby.pt
"""

from __future__ import annotations

import argparse
import sys

HELP = "train an IL or RL (SAC) nominal policy in a scene"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("kind", choices=("il", "rl"), help="il: behaviour cloning + DAgger; rl: SAC")
    parser.add_argument("--scene", required=True, help="built-in scene name or scene folder/file")
    parser.add_argument(
        "--budget",
        type=int,
        default=None,
        help="il: expert episodes (DAgger rounds get half as many each; default 24); rl: agent steps at 5 Hz (default 25000)",
    )
    parser.add_argument("--dagger-iterations", type=int, default=None, help="il only: DAgger rounds (default 2)")
    parser.add_argument("--epochs", type=int, default=None, help="il only: passes over the data per round (default 8)")
    parser.add_argument("--demos", type=int, default=None, help="rl only: expert episodes put in the replay buffer first (default 40; 0 = none)")
    parser.add_argument("--checkpoint-every", type=int, default=0, help="rl only: also save the policy every N agent steps as <out stem>-<N>.pt")
    parser.add_argument("--seed", type=int, default=0, help="seed of the network, batching and exploration")
    parser.add_argument("--out", default=None, help="policy file to write (default runs/nominal/{kind}-{scene}.pt)")
    parser.add_argument("--quiet", action="store_true", help="no progress bar")
    ship = parser.add_mutually_exclusive_group()
    ship.add_argument("--ship", action="store_true", help="after training, copy the policy into the package's shipped policies (built-in scenes only)")
    ship.add_argument("--ship-only", action="store_true", help="no training: ship the existing --out file (default runs/nominal/{kind}-{scene}.pt)")
    parser.add_argument(
        "--wall-s", type=float, default=None, help="with --ship-only: training wall time to record, s, for a file that has none (not trained by this command)"
    )


def run(args: argparse.Namespace) -> int:
    try:
        if args.wall_s is not None and not args.ship_only:
            raise ValueError("--wall-s is for --ship-only (a trained run records its own wall time)")
        if args.ship or args.ship_only:
            _check_shippable(args.scene)
        if args.ship_only:
            path = _source(args)
        else:
            path = _train_timed(args)
            if args.kind == "rl":
                print(_validation_table(path))
            print(f"wrote {path}")
        if args.ship or args.ship_only:
            print(_ship(path, args))
    except ValueError as err:  # bad scene or budget: SceneError and ConfigError are ValueErrors too
        print(f"dcbf train-nominal: error: {err}", file=sys.stderr)
        return 2
    return 0


def _train_timed(args: argparse.Namespace):
    """Train; record the wall time (s) in the written file's ``training`` entry."""
    import time

    from teacher_drake.nominal.files import update_training

    start = time.perf_counter()
    path = _train(args)
    return update_training(path, wall_s=round(time.perf_counter() - start, 1))


def _source(args: argparse.Namespace):
    """The file --ship-only ships: --out, else the default path of (kind, scene); ValueError when it is not there or of the other kind."""
    from pathlib import Path

    from teacher_drake.nominal.files import default_path, read_policy_file

    path = Path(args.out) if args.out is not None else default_path(args.kind, args.scene)
    record = read_policy_file(path)
    if record["kind"] != args.kind:
        raise ValueError(f"{path}: a {record['kind']!r} policy, not {args.kind!r}")
    return path


def reproducing_command(record: dict) -> str | None:
    """The `dcbf train-nominal` command line whose config is the record's, when --budget and --seed alone give it; else None."""
    from teacher_drake.config import to_dict

    kind, config = record["kind"], record["config"]
    budget = config["expert_episodes"] if kind == "il" else config["timesteps"]
    defaults = argparse.Namespace(kind=kind, budget=budget, seed=config["seed"], dagger_iterations=None, epochs=None, demos=None, checkpoint_every=0)
    try:
        same = to_dict(_config(defaults)) == config
    except ValueError:
        return None
    return f"dcbf train-nominal {kind} --scene {record['scene']} --budget {budget} --seed {config['seed']}" if same else None


def _check_shippable(scene: str) -> None:
    """ValueError unless ``scene`` names a built-in scene (the only ones with shipped policies), checked before training."""
    from teacher_drake.world.scene import builtin_scenes

    if scene not in builtin_scenes():
        raise ValueError(f"--ship: policies are shipped for the built-in scenes only ({', '.join(builtin_scenes())}), not {scene!r}")


def _ship(path, args: argparse.Namespace) -> str:
    from teacher_drake.nominal.files import read_policy_file, ship_policy_file
    from teacher_drake.provenance import file_sha256

    record = read_policy_file(path)
    if record["scene"] != args.scene:
        raise ValueError(f"{path}: trained for scene {record['scene']!r}, not {args.scene!r}")
    shipped = ship_policy_file(path, wall_s=args.wall_s, command=reproducing_command(record))
    return f"shipped {shipped} ({shipped.stat().st_size / 1024:.0f} kB, sha256 {file_sha256(shipped)[:12]}...)"


def _validation_table(path) -> str:
    """The SAC run's validation history from its file, as a markdown table, marking the policy kept."""
    from teacher_drake.nominal.files import read_policy_file

    training = read_policy_file(path)["training"]
    history = training.get("validation", [])
    if not history:
        return f"no validation point reached: kept the final policy (step {training['step']})"
    rows = [f"| {h['step']} | {100 * h['SR']:.0f} | {h['return']:.2f} |{' kept' if h['step'] == training['step'] else ''}" for h in history]
    return "\n".join(["| agent steps | validation SR (%) | mean return |", "|---:|---:|---:|", *rows])


def _train(args: argparse.Namespace):
    from teacher_drake.nominal.files import default_path

    out = args.out if args.out is not None else default_path(args.kind, args.scene)
    config = _config(args)
    if args.kind == "il":
        from teacher_drake.nominal.il import train_il

        return train_il(args.scene, out, config, quiet=args.quiet)
    from teacher_drake.nominal.rl import train_rl

    return train_rl(args.scene, out, config, checkpoint_every=args.checkpoint_every, quiet=args.quiet)


def _config(args: argparse.Namespace):
    """The ILConfig or RLConfig the arguments ask for; ValueError for arguments of the other kind or a bad budget."""
    from dataclasses import replace

    if args.budget is not None and args.budget < 1:
        raise ValueError(f"--budget must be >= 1, got {args.budget}")
    if args.kind == "il":
        from teacher_drake.nominal.il import ILConfig

        config = ILConfig(seed=args.seed)
        if args.budget is not None:
            config = replace(config, expert_episodes=args.budget, dagger_episodes=max(1, args.budget // 2))
        if args.dagger_iterations is not None:
            config = replace(config, dagger_iterations=args.dagger_iterations)
        if args.epochs is not None:
            config = replace(config, epochs=args.epochs)
        if args.demos is not None or args.checkpoint_every:
            raise ValueError("--demos and --checkpoint-every are for rl only")
        return config
    if args.dagger_iterations is not None or args.epochs is not None:
        raise ValueError("--dagger-iterations and --epochs are for il only")
    from teacher_drake.nominal.rl import RLConfig

    config = RLConfig(seed=args.seed)
    if args.budget is not None:
        config = replace(config, timesteps=args.budget, learning_starts=min(config.learning_starts, max(1, args.budget // 4)))
    if args.demos is not None:
        config = replace(config, demo_episodes=args.demos)
    return config
