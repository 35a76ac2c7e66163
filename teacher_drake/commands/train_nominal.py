"""Train a learned nominal navigation policy in one scene and save it as a policy file.

  il  behaviour cloning of the privileged expert from RGB, with DAgger rounds
  rl  Soft Actor-Critic (stable-baselines3) on the world as a Gymnasium env, acting at 5 Hz,
      its replay buffer seeded with expert demonstrations

The file (weights + the config that made them) is loaded by `dcbf eval --nominal PATH`,
or by the bare name `il`/`rl` when written to the default runs/nominal/{kind}-{scene}.pt.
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


def run(args: argparse.Namespace) -> int:
    try:
        path = _train(args)
    except ValueError as err:  # bad scene or budget: SceneError and ConfigError are ValueErrors too
        print(f"dcbf train-nominal: error: {err}", file=sys.stderr)
        return 2
    if args.kind == "rl":
        print(_validation_table(path))
    print(f"wrote {path}")
    return 0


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
    from dataclasses import replace

    from teacher_drake.nominal.files import default_path

    out = args.out if args.out is not None else default_path(args.kind, args.scene)
    if args.budget is not None and args.budget < 1:
        raise ValueError(f"--budget must be >= 1, got {args.budget}")
    if args.kind == "il":
        from teacher_drake.nominal.il import ILConfig, train_il

        config = ILConfig(seed=args.seed)
        if args.budget is not None:
            config = replace(config, expert_episodes=args.budget, dagger_episodes=max(1, args.budget // 2))
        if args.dagger_iterations is not None:
            config = replace(config, dagger_iterations=args.dagger_iterations)
        if args.epochs is not None:
            config = replace(config, epochs=args.epochs)
        if args.demos is not None or args.checkpoint_every:
            raise ValueError("--demos and --checkpoint-every are for rl only")
        return train_il(args.scene, out, config, quiet=args.quiet)
    if args.dagger_iterations is not None or args.epochs is not None:
        raise ValueError("--dagger-iterations and --epochs are for il only")
    from teacher_drake.nominal.rl import RLConfig, train_rl

    config = RLConfig(seed=args.seed)
    if args.budget is not None:
        config = replace(config, timesteps=args.budget, learning_starts=min(config.learning_starts, max(1, args.budget // 4)))
    if args.demos is not None:
        config = replace(config, demo_episodes=args.demos)
    return train_rl(args.scene, out, config, checkpoint_every=args.checkpoint_every, quiet=args.quiet)
