"""Same as `formation-env train` (formation_env/training/train.py), for a checkout without the CLI on PATH.

    python baselines/train.py --config baselines/configs/ppo_residual_apf4.toml --out baselines/checkpoints/ppo_residual_apf4
"""

import sys

from formation_env.training.train import main

if __name__ == "__main__":
    sys.exit(main())
