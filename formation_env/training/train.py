"""Train a shared-parameter PPO or SAC policy on the vector env (read top to bottom).

    formation-env train --config baselines/configs/ppo_residual_apf4.toml --out baselines/checkpoints/ppo_residual_apf4

Writes OUT/model.zip, vecnormalize.pkl, config.json (config, seed, command, throughput),
progress.csv (and TensorBoard events when tensorboard is installed), checkpoints/, the evaluation
harness's periodic scores ([eval] table: eval.csv, best-scoring snapshot in best/) and
training_curve.png. `--resume` continues from OUT/model.zip. Needs the `rl` extra.
"""

from __future__ import annotations

import argparse
import csv
import importlib.util
import io
import json
import os
import shutil
import sys
import time
from pathlib import Path

import numpy as np
import stable_baselines3
import torch
from stable_baselines3.common.callbacks import BaseCallback, CheckpointCallback
from stable_baselines3.common.logger import configure
from stable_baselines3.common.vec_env import VecMonitor, VecNormalize

from .arguments import add_train_arguments
from ..envs.residual import ResidualVectorEnv
from ..envs.sb3_vec import FormationSB3VecEnv, MaskAbsentSlots
from ..envs.vector import FormationVectorEnv
from ..evaluation.harness import _atomic_write, evaluate
from ..evaluation.plots import pyplot, save_png
from ..policies.sb3 import ALGORITHMS
from ..scenarios import RewardWeights
from ..scenarios.loader import tomllib

TABLES = ("env", "algo", "train")
POLICY_KEYS = ("net_arch", "log_std_init")  # [algo] keys that configure the network (policy_kwargs)
EVAL_COLUMNS = ("timesteps", "wall_s", "score", "score_ci95", "formation_error_mean", "formation_error_final",
                "collisions_robot", "collisions_obstacle", "success")


def load_config(path):
    """The training config: [env] vector-env kwargs, [algo] name + SB3 kwargs, [train] budget,
    optional [residual] {base, scale} and [eval] {suite, episodes, every, seed}. `path` is a
    TOML file, a JSON file (.json) or an already-parsed dict, checked the same way."""
    cfg = path
    if not isinstance(path, dict):
        if not Path(path).is_file():
            raise FileNotFoundError(f"no training config at {path}")
        text = Path(path).read_text()
        cfg = json.loads(text) if str(path).endswith(".json") else tomllib.loads(text)
    for table in TABLES:
        if table not in cfg:
            raise ValueError(f"{path}: missing [{table}] table")
    name = cfg["algo"].get("name", "").upper()
    if name not in ALGORITHMS:
        raise ValueError(f"{path}: [algo] name must be one of {ALGORITHMS}, got {cfg['algo'].get('name')!r}")
    return cfg


def make_env(env_cfg, seed, curriculum_obstacles=None, residual=None):
    """The SB3 VecEnv (VecMonitor) of the [env] worlds; with `residual` {base, scale} actions correct that base's."""
    kwargs = dict(env_cfg)
    if "reward" in kwargs:  # a [env.reward] table of RewardWeights fields
        kwargs["reward"] = RewardWeights(**kwargs["reward"])
    if curriculum_obstacles is not None:
        kwargs["num_obstacles"] = curriculum_obstacles
    venv = FormationVectorEnv(seed=seed, **kwargs)
    if residual:
        venv = ResidualVectorEnv(venv, **residual)
    return VecMonitor(FormationSB3VecEnv(venv))


def new_model(algo_cfg, venv, seed):
    """A fresh SB3 model of the [algo] table (name, SB3 arguments, network keys) on `venv`, CPU."""
    algo = getattr(stable_baselines3, algo_cfg["name"].upper())
    kwargs = {k: v for k, v in algo_cfg.items() if k != "name" and k not in POLICY_KEYS}
    policy_kwargs = {"net_arch": [128, 128], **{k: v for k, v in algo_cfg.items() if k in POLICY_KEYS}}
    return algo("MlpPolicy", venv, seed=seed, device="cpu", policy_kwargs=policy_kwargs, verbose=0, **kwargs)


def train(config, out, seed=None, timesteps=None, resume=False, progress=True, command=None):
    """Train as `config` (a TOML path or dict) says and write everything into `out`; returns the metadata
    written to OUT/config.json (throughput in robot transitions per second)."""
    cfg = load_config(config)
    run = cfg["train"]
    seed = int(run.get("seed", 0)) if seed is None else seed
    timesteps = int(timesteps or run["timesteps"])
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    torch.set_num_threads(int(run.get("torch_threads", 1)))

    stages = run.get("curriculum_obstacles") or [None]  # obstacle counts, e.g. [0, 2, 4]: equal shares of the budget
    residual = cfg.get("residual")
    raw = make_env(cfg["env"], seed, stages[0], residual)
    if resume and (out / "vecnormalize.pkl").exists():
        venv = VecNormalize.load(str(out / "vecnormalize.pkl"), raw)
    else:
        venv = VecNormalize(raw, norm_obs=True, norm_reward=True, clip_obs=10.0, gamma=cfg["algo"].get("gamma", 0.99))
    algo_name = cfg["algo"]["name"].upper()
    if resume and (out / "model.zip").exists():
        model = getattr(stable_baselines3, algo_name).load(str(out / "model.zip"), env=venv, device="cpu")
    else:
        model = new_model(cfg["algo"], venv, seed)
    tensorboard = importlib.util.find_spec("tensorboard") is not None
    model.set_logger(configure(str(out), ["csv", "tensorboard"] if tensorboard else ["csv"]))

    meta = {"algorithm": algo_name, "config": cfg, "seed": seed, "timesteps": timesteps,
            "command": command or " ".join([os.path.basename(sys.executable), *sys.argv]),
            "versions": {"stable_baselines3": stable_baselines3.__version__, "torch": torch.__version__}}
    _write_meta(out, meta)  # written first, so that checkpoints taken on the way load as policies

    evaluator = _Evaluator(out, meta, **cfg["eval"]) if "eval" in cfg else None
    callbacks = [CheckpointCallback(save_freq=max(timesteps // 10 // venv.num_envs, 1),
                                    save_path=str(out / "checkpoints"), save_vecnormalize=True),
                 MaskAbsentSlots() if algo_name == "PPO" else None,  # absent robot slots stay out of the update
                 evaluator, _Progress(timesteps, model.num_timesteps, evaluator) if progress else None]
    callbacks = [c for c in callbacks if c is not None]
    start = time.time()
    per_stage = timesteps // len(stages)
    resumed, current = model.num_timesteps > 0, 0
    for k, obstacles in enumerate(stages):
        # A resumed run picks the curriculum up where it stopped, towards the same total budget.
        todo = (k + 1) * per_stage - model.num_timesteps if resumed else per_stage
        if todo <= 0:
            continue
        if k != current:  # next curriculum stage: same normalizer and model, more obstacles
            venv.venv = make_env(cfg["env"], seed + k, obstacles, residual)
            model.set_env(venv)
            current = k
        model.learn(todo, callback=callbacks, reset_num_timesteps=False, progress_bar=False)
    elapsed = time.time() - start
    if progress:
        sys.stderr.write("\n")

    model.save(str(out / "model.zip"))
    venv.save(str(out / "vecnormalize.pkl"))
    eval_seconds = evaluator.seconds if evaluator else 0.0
    if evaluator is not None:
        evaluator.run(model.num_timesteps)  # the final policy's score closes the curve
    meta.update(train_seconds=elapsed, eval_seconds=eval_seconds,
                env_steps_per_second=timesteps / max(elapsed - eval_seconds, 1e-9))
    _write_meta(out, meta)
    _curve(out)
    return meta


class _Progress(BaseCallback):
    """A progress line on stderr every 2 s: steps, collection throughput, return, last score."""

    def __init__(self, total, start_steps, evaluator=None):
        super().__init__()
        self.total, self.start, self.start_steps, self.shown = total, time.time(), start_steps, 0.0
        self.evaluator = evaluator

    def _on_step(self):
        now = time.time()
        if now - self.shown >= 2.0:
            self.shown = now
            done = self.num_timesteps - self.start_steps
            busy = now - self.start - (self.evaluator.seconds if self.evaluator else 0.0)
            rate = done / max(busy, 1e-9)
            ep = [e["r"] for e in self.model.ep_info_buffer] if self.model.ep_info_buffer else [float("nan")]
            last = float(self.evaluator.rows[-1]["score"]) if self.evaluator and self.evaluator.rows else float("nan")
            sys.stderr.write(f"\r{done:>10d}/{self.total} steps  {rate:7.0f} steps/s  ep_return {np.mean(ep):9.2f}  "
                             f"score {last:5.1f}  ETA {(self.total - done) / max(rate, 1e-9):6.0f} s")
            sys.stderr.flush()
        return True


class _Evaluator(BaseCallback):
    """Every `every` robot transitions: snapshot the model (with its normalizer and config) and
    score it with the evaluation harness on `suite`, `episodes` seeds from `seed` (kept apart
    from the seeds results are reported on); one row per evaluation in OUT/eval.csv."""

    def __init__(self, out, meta, suite="standard", episodes=1, every=5_000_000, seed=1000):
        super().__init__()
        self.out, self.meta = Path(out), meta
        self.suite, self.episodes, self.every, self.seed = suite, int(episodes), int(every), int(seed)
        self.rows, self.seconds, self.start = [], 0.0, time.time()
        if (self.out / "eval.csv").exists():  # a resumed run extends its curve
            self.rows = list(csv.DictReader((self.out / "eval.csv").open()))

    def _on_training_start(self):  # at every learn() call: the next multiple of `every` from here
        self.next_at = (self.num_timesteps // self.every + 1) * self.every

    def _on_step(self):
        if self.num_timesteps >= self.next_at:
            self.next_at += self.every
            self.run(self.num_timesteps)
        return True

    def run(self, timesteps):
        """Score the current model now; appends to and rewrites OUT/eval.csv."""
        t0 = time.time()
        snap = self.out / "checkpoints" / f"eval_{timesteps}"
        snap.mkdir(parents=True, exist_ok=True)
        self.model.save(str(snap / "model.zip"))
        normalizer = self.model.get_vec_normalize_env()
        if normalizer is not None:
            normalizer.save(str(snap / "vecnormalize.pkl"))
        _write_meta(snap, self.meta)
        name = f"sb3:{snap / 'model.zip'}"
        _, summary = evaluate([name], suite=self.suite, episodes=self.episodes, seed=self.seed, progress=False)
        overall = summary[name]["all"]
        row = {"timesteps": timesteps, "wall_s": round(t0 - self.start, 1), "score": overall["score"]["mean"],
               "score_ci95": overall["score"]["ci95"], **{k: overall[k]["mean"] for k in EVAL_COLUMNS[4:]}}
        self.rows.append(row)
        buf = io.StringIO()
        writer = csv.DictWriter(buf, EVAL_COLUMNS)
        writer.writeheader()
        writer.writerows(self.rows)
        _atomic_write(self.out / "eval.csv", buf.getvalue())
        earlier = [float(r["score"]) for r in self.rows[:-1]]
        if row["score"] is not None and (not earlier or row["score"] > max(earlier)):
            _replace_dir(snap, self.out / "best")  # the best score so far on the evaluation seeds
        self.seconds += time.time() - t0


def _replace_dir(src, dest):
    """Copy directory src to dest, replacing dest; a reader sees the old or the new copy."""
    tmp = dest.with_name(dest.name + ".tmp")
    shutil.rmtree(tmp, ignore_errors=True)
    shutil.copytree(src, tmp)
    old = dest.with_name(dest.name + ".old")
    if dest.exists():
        os.replace(dest, old)
    os.replace(tmp, dest)
    shutil.rmtree(old, ignore_errors=True)


def _write_meta(out, meta):
    _atomic_write(Path(out) / "config.json", json.dumps(meta, indent=2) + "\n")


def _curve(out):
    """training_curve.png: mean episode return against robot transitions (and the evaluation score, if any)."""
    path = out / "progress.csv"
    if not path.exists():
        return
    rows = list(csv.DictReader(path.open()))
    xs = [float(r["time/total_timesteps"]) for r in rows if r.get("rollout/ep_rew_mean")]
    ys = [float(r["rollout/ep_rew_mean"]) for r in rows if r.get("rollout/ep_rew_mean")]
    if not xs:
        return
    evals = list(csv.DictReader((out / "eval.csv").open())) if (out / "eval.csv").exists() else []
    fig, axes = pyplot().subplots(1, 2 if evals else 1, figsize=(11 if evals else 6, 3.5), squeeze=False)
    axes[0, 0].plot(xs, ys)
    axes[0, 0].set(xlabel="robot transitions", ylabel="mean episode return (training)")
    if evals:
        axes[0, 1].plot([float(r["timesteps"]) for r in evals], [float(r["score"]) for r in evals], marker="o")
        axes[0, 1].set(xlabel="robot transitions", ylabel="score (evaluation harness)", ylim=(0, 100))
    save_png(fig, out / "training_curve.png")


def run_from_args(args):
    """Run `train` for parsed arguments and print where the model went."""
    command = " ".join(["formation-env train", *(f"--{k} {v}" for k in ("config", "out", "seed", "timesteps")
                                                   if (v := getattr(args, k)) is not None),
                        *(["--resume"] if args.resume else [])])
    meta = train(args.config, args.out, args.seed, args.timesteps, args.resume, command=command)
    print(f"saved {Path(args.out) / 'model.zip'} after {meta['timesteps']} steps in {meta['train_seconds']:.0f} s "
          f"({meta['env_steps_per_second']:.0f} steps/s)")
    return 0


def main(argv=None):
    """`python -m formation_env.training.train --config C --out D`."""
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    add_train_arguments(parser)
    return run_from_args(parser.parse_args(argv))


if __name__ == "__main__":
    sys.exit(main())
