"""Arguments of `formation-env train` (no stable-baselines3 import, so the CLI can list them), and
the argparse types of the CLI's counts and seeds."""

from __future__ import annotations

import argparse


def at_least(low):
    """An argparse type: an integer >= `low` (counts: 1, seeds: 0), else argparse's one-line error."""

    def parse(text):
        try:
            value = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"must be an integer >= {low}, got {text!r}") from None
        if value < low:
            raise argparse.ArgumentTypeError(f"must be >= {low}, got {value}")
        return value

    return parse


COUNT, SEED = at_least(1), at_least(0)


def add_train_arguments(parser):
    """Arguments of the training command (`formation-env train`, `python -m formation_env.training.train`)."""
    parser.add_argument("--config", required=True, help="training config (TOML or JSON), e.g. baselines/configs/ppo_residual_apf4.toml")
    parser.add_argument("--out", required=True, help="output directory")
    parser.add_argument("--seed", type=SEED, default=None, help="overrides [train].seed")
    parser.add_argument("--timesteps", type=COUNT, default=None,
                        help="robot transitions, overrides [train].timesteps; rounded up to whole rollouts (said before training)")
    parser.add_argument("--checkpoint-every", type=COUNT, default=None,
                        help="robot transitions between snapshots in OUT/checkpoints (overrides [train].checkpoint_every; "
                             "default: 5 per run)")
    parser.add_argument("--resume", action="store_true", help="continue from OUT/model.zip towards the same total")
