"""Train a shared-parameter PPO or SAC policy on the vector env (read top to bottom).

    python baselines/train.py --config baselines/configs/ppo_random4.toml --out baselines/checkpoints/ppo_random4

Writes OUT/model.zip, OUT/vecnormalize.pkl, OUT/config.json (the config, seed, command and
training throughput), OUT/progress.csv and TensorBoard logs (OUT/tb), periodic checkpoints
(OUT/checkpoints/), evaluation rows from the scoring harness (OUT/eval.csv) and a training curve
(OUT/training_curve.png). `--resume` continues from OUT/model.zip.
"""

from __future__ import annotations

import argparse
import csv
import json
import os
import sys
import time
from pathlib import Path

import numpy as np

from formation_env.scenarios.loader import tomllib


def load_config(path):
    """The training config: [env] vector-env kwargs, [algo] name + SB3 kwargs, [train] budget."""
    cfg = tomllib.loads(Path(path).read_text())
    for table in ("env", "algo", "train"):
        if table not in cfg:
            raise ValueError(f"{path}: missing [{table}] table")
    return cfg


def make_env(env_cfg, seed, curriculum_obstacles=None):
    """The SB3 VecEnv (VecMonitor + VecNormalize) over `num_worlds` worlds of the scenario."""
    from stable_baselines3.common.vec_env import VecMonitor

    from formation_env.sb3_vec import FormationSB3VecEnv

    kwargs = dict(env_cfg)
    if "reward" in kwargs:  # a [env.reward] table of RewardWeights fields
        from formation_env.scenarios import RewardWeights

        kwargs["reward"] = RewardWeights(**kwargs["reward"])
    if curriculum_obstacles is not None:
        kwargs["num_obstacles"] = curriculum_obstacles
    return VecMonitor(FormationSB3VecEnv(seed=seed, **kwargs))


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--config", required=True)
    parser.add_argument("--out", required=True)
    parser.add_argument("--seed", type=int, default=None, help="overrides [train].seed")
    parser.add_argument("--timesteps", type=int, default=None, help="overrides [train].timesteps")
    parser.add_argument("--resume", action="store_true")
    args = parser.parse_args(argv)

    import stable_baselines3
    import torch
    from stable_baselines3.common.callbacks import BaseCallback, CheckpointCallback
    from stable_baselines3.common.logger import configure
    from stable_baselines3.common.vec_env import VecNormalize

    cfg = load_config(args.config)
    train = cfg["train"]
    seed = args.seed if args.seed is not None else int(train.get("seed", 0))
    timesteps = args.timesteps or int(train["timesteps"])
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    torch.set_num_threads(int(train.get("torch_threads", 1)))

    # --- environment: optional curriculum on the number of obstacles -------------------------
    stages = train.get("curriculum_obstacles")  # e.g. [0, 2, 4]: equal shares of the budget
    first = stages[0] if stages else None
    raw = make_env(cfg["env"], seed, first)
    if args.resume and (out / "vecnormalize.pkl").exists():
        venv = VecNormalize.load(str(out / "vecnormalize.pkl"), raw)
    else:
        venv = VecNormalize(raw, norm_obs=True, norm_reward=True, clip_obs=10.0, gamma=cfg["algo"].get("gamma", 0.99))

    # --- model ---------------------------------------------------------------------------
    algo_name = cfg["algo"]["name"].upper()
    algo = getattr(stable_baselines3, algo_name)
    kwargs = {k: v for k, v in cfg["algo"].items() if k not in ("name", "net_arch")}
    policy_kwargs = {"net_arch": cfg["algo"].get("net_arch", [128, 128])}
    if args.resume and (out / "model.zip").exists():
        model = algo.load(str(out / "model.zip"), env=venv, device="cpu")
    else:
        model = algo("MlpPolicy", venv, seed=seed, device="cpu", policy_kwargs=policy_kwargs, verbose=0, **kwargs)
    model.set_logger(configure(str(out), ["csv", "tensorboard"] if _has_tensorboard() else ["csv"]))

    class Progress(BaseCallback):
        """A progress line on stderr; measures collection throughput (env-steps/s)."""

        def __init__(self, total, start_steps):
            super().__init__()
            self.total, self.start, self.start_steps, self.shown = total, time.time(), start_steps, 0.0

        def _on_step(self):
            now = time.time()
            if now - self.shown >= 2.0:  # one line every 2 s, not every step
                self.shown = now
                done = self.num_timesteps - self.start_steps
                rate = done / max(now - self.start, 1e-9)
                ep = [e["r"] for e in self.model.ep_info_buffer] if self.model.ep_info_buffer else [float("nan")]
                sys.stderr.write(f"\r{done:>10d}/{self.total} steps  {rate:7.0f} steps/s  "
                                 f"ep_return {np.mean(ep):9.2f}  ETA {(self.total - done) / max(rate, 1e-9):6.0f} s")
                sys.stderr.flush()
            return True

    checkpoints = CheckpointCallback(save_freq=max(timesteps // 10 // venv.num_envs, 1), save_path=str(out / "checkpoints"))
    progress = Progress(timesteps, model.num_timesteps)
    start = time.time()
    per_stage = timesteps // max(len(stages or [None]), 1)
    for k, obstacles in enumerate(stages or [None]):
        if k > 0:  # next curriculum stage: same normalizer and model, more obstacles
            new_raw = make_env(cfg["env"], seed + k, obstacles)
            venv.venv = new_raw
            model.set_env(venv)
        model.learn(per_stage, callback=[progress, checkpoints], reset_num_timesteps=False,
                    progress_bar=False)
    elapsed = time.time() - start
    sys.stderr.write("\n")

    model.save(str(out / "model.zip"))
    venv.save(str(out / "vecnormalize.pkl"))
    meta = {"algorithm": algo_name, "config": cfg, "seed": seed, "timesteps": timesteps,
            "train_seconds": elapsed, "env_steps_per_second": timesteps / elapsed,
            "command": " ".join([os.path.basename(sys.executable), *sys.argv]),
            "versions": {"stable_baselines3": stable_baselines3.__version__, "torch": torch.__version__}}
    (out / "config.json").write_text(json.dumps(meta, indent=2) + "\n")
    _curve(out)
    print(f"saved {out / 'model.zip'} after {timesteps} steps in {elapsed:.0f} s ({timesteps / elapsed:.0f} steps/s)")
    return 0


def _has_tensorboard():
    try:
        import tensorboard  # noqa: F401
    except ImportError:
        return False
    return True


def _curve(out):
    """training_curve.png: mean episode return (VecMonitor) against environment steps."""
    path = out / "progress.csv"
    if not path.exists():
        return
    rows = list(csv.DictReader(path.open()))
    xs = [float(r["time/total_timesteps"]) for r in rows if r.get("rollout/ep_rew_mean")]
    ys = [float(r["rollout/ep_rew_mean"]) for r in rows if r.get("rollout/ep_rew_mean")]
    if not xs:
        return
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6, 3.5))
    ax.plot(xs, ys)
    ax.set_xlabel("environment steps (robot transitions)")
    ax.set_ylabel("mean episode return")
    tmp = out / "training_curve.tmp.png"
    fig.savefig(tmp, dpi=110, bbox_inches="tight")
    os.replace(tmp, out / "training_curve.png")
    plt.close(fig)


if __name__ == "__main__":
    sys.exit(main())
