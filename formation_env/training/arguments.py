"""Arguments of `formation-env train` (no stable-baselines3 import, so the CLI can list them)."""

from __future__ import annotations


def add_train_arguments(parser):
    """Arguments of the training command (`formation-env train`, `python -m formation_env.training.train`)."""
    parser.add_argument("--config", required=True, help="training config (TOML or JSON), e.g. baselines/configs/ppo_residual_apf4.toml")
    parser.add_argument("--out", required=True, help="output directory")
    parser.add_argument("--seed", type=int, default=None, help="overrides [train].seed")
    parser.add_argument("--timesteps", type=int, default=None, help="overrides [train].timesteps")
    parser.add_argument("--resume", action="store_true", help="continue from OUT/model.zip")
