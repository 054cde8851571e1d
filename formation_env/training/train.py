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
import math
import os
import shutil
import sys
import time
from pathlib import Path

import numpy as np
import stable_baselines3
import torch
from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.logger import configure
from stable_baselines3.common.vec_env import VecMonitor, VecNormalize

from .arguments import add_train_arguments
from .imitation import CriticWarmup, check_imitation, check_warmup, imitate
from ..envs.decision import check_action_repeat
from ..envs.residual import ResidualVectorEnv
from ..envs.sb3_vec import FormationSB3VecEnv, MaskAbsentSlots
from ..envs.vector import FormationVectorEnv
from ..evaluation.harness import atomic_write, evaluate, progress_bar
from ..evaluation.plots import pyplot, save_png
from ..policies.central_critic import CentralCriticPolicy
from ..policies.features import SIGNED_FEATURES, feature_version
from ..policies.sb3 import ALGORITHMS
from ..scenarios import RewardWeights, get_scenario
from ..scenarios.loader import tomllib

TABLES = ("env", "algo", "train")
POLICY_KEYS = ("net_arch", "log_std_init")  # [algo] keys that configure the network (policy_kwargs)
OUR_KEYS = ("name", "horizon_s", "learning_rate_final")  # [algo] keys that are not SB3 arguments
EVAL_COLUMNS = ("timesteps", "wall_s", "score", "score_ci95", "formation_error_mean", "formation_error_final",
                "collisions_robot", "collisions_obstacle", "success")


def load_config(path):
    """The training config: [env] vector-env kwargs, [algo] name + SB3 kwargs, [train] budget,
    optional [residual] {base, scale}, [eval] {suite, episodes, every, seed} and a warm start,
    [imitate] (imitation.py) or [init] {model, log_std, critic_warmup} (`check_init`). `path` is
    a TOML file, a JSON file (.json) or an already-parsed dict, checked the same way; [env]
    `features` comes back as its feature set (0, 1 or 2)."""
    cfg = path
    if not isinstance(path, dict):
        if not Path(path).is_file():
            raise FileNotFoundError(f"no training config at {path}")
        text = Path(path).read_text()
        try:
            cfg = json.loads(text) if str(path).endswith(".json") else tomllib.loads(text)
        except ValueError as err:  # TOMLDecodeError and JSONDecodeError
            raise ValueError(f"{path}: not valid {'JSON' if str(path).endswith('.json') else 'TOML'}: {err}") from None
    for table in TABLES:
        if table not in cfg:
            raise ValueError(f"{path}: missing [{table}] table")
    name = cfg["algo"].get("name", "").upper()
    if name not in ALGORITHMS:
        raise ValueError(f"{path}: [algo] name must be one of {ALGORITHMS}, got {cfg['algo'].get('name')!r}")
    for key in ("timesteps", "checkpoint_every"):
        low = 0 if key == "timesteps" and "imitate" in cfg else 1  # imitation alone trains no PPO step
        if not isinstance(cfg["train"].get(key, 1), int) or cfg["train"].get(key, 1) < low:
            raise ValueError(f"{path}: [train] {key} must be an integer >= {low}, got {cfg['train'][key]!r}")
    if cfg["env"].get("central_critic") and name != "PPO":
        raise ValueError(f"{path}: [env] central_critic is an actor-critic for PPO, not for {name}")
    if "imitate" in cfg:
        if name != "PPO" or "residual" in cfg:
            raise ValueError(f"{path}: [imitate] warm-starts a PPO actor that acts alone: not with {name} or [residual]")
        cfg = {**cfg, "imitate": check_imitation(cfg["imitate"], path)}
    if "init" in cfg:
        if name != "PPO" or "imitate" in cfg or "residual" in cfg:
            raise ValueError(f"{path}: [init] continues a PPO checkpoint's network: not with {name}, [imitate] or [residual]")
        cfg = {**cfg, "init": check_init(cfg["init"], path)}
    try:
        check_action_repeat(cfg["env"].get("action_repeat", 1))
        if "features" in cfg["env"]:
            cfg = {**cfg, "env": {**cfg["env"], "features": feature_version(cfg["env"]["features"])}}
    except ValueError as err:
        raise ValueError(f"{path}: [env] {err}") from None
    if "horizon_s" in cfg["algo"]:
        cfg = {**cfg, "algo": {**cfg["algo"], "gamma": decision_gamma(cfg, path)}}
    if "learning_rate_final" in cfg["algo"]:
        for key in ("learning_rate", "learning_rate_final"):
            rate = cfg["algo"].get(key, 3e-4)
            if isinstance(rate, bool) or not isinstance(rate, (int, float)) or not rate >= 0:
                raise ValueError(f"{path}: [algo] {key} must be a number >= 0 with learning_rate_final, got {rate!r}")
    return cfg


def check_init(table, path="config"):
    """The [init] table: `model` (a PPO model.zip whose weights, and normalizer statistics when a
    vecnormalize.pkl lies beside it, start the run), `log_std` (the exploration it resumes with,
    default: the checkpoint's) and `critic_warmup` (updates with the actor frozen, default 0)."""
    unknown = sorted(set(table) - {"model", "log_std", "critic_warmup"})
    if unknown:
        raise ValueError(f"{path}: unknown [init] key(s) {unknown}; valid: ['critic_warmup', 'log_std', 'model']")
    if not Path(str(table.get("model", ""))).is_file():
        raise ValueError(f"{path}: [init] model must be a model.zip file, got {table.get('model')!r}")
    check_warmup(table.get("critic_warmup", 0), "init", path)
    log_std = table.get("log_std")
    if log_std is not None and (isinstance(log_std, bool) or not isinstance(log_std, (int, float)) or not math.isfinite(log_std)):
        raise ValueError(f"{path}: [init] log_std must be a finite number, got {log_std!r}")
    return {"log_std": None, "critic_warmup": 0, **table}


def start_from(model, venv, table, features=0):
    """Load [init]'s checkpoint into `model` (the run's own, so its schedule, gamma and budget are
    the config's): the policy's weights, the normalizer's observation statistics, then `log_std`.
    A checkpoint on feature set 1 may start a run on set 2 (`features`): the signed-offset inputs
    come last and their weights start at zero, so the network first acts exactly as loaded."""
    source = stable_baselines3.PPO.load(table["model"], device="cpu")
    (have,), (want,) = source.observation_space.shape, model.observation_space.shape
    sidecar = Path(table["model"]).with_name("config.json")
    was = feature_version(json.loads(sidecar.read_text())["config"]["env"].get("features", False)) if sidecar.is_file() else 0
    if want != have and not (want - have == len(SIGNED_FEATURES) and (was, features) == (1, 2)):
        raise ValueError(f"[init] {table['model']} reads observations of shape {(have,)} (feature set {was}), "
                         f"this run's are {(want,)} (feature set {features})")
    weights = {k: torch.cat([w, w.new_zeros(w.shape[0], want - have)], 1) if w.ndim == 2 and w.shape[1] == have else w
               for k, w in source.policy.state_dict().items()}
    try:
        model.policy.load_state_dict(weights)
    except RuntimeError as err:
        raise ValueError(f"[init] {table['model']} has another network than [algo] net_arch: {err}") from None
    stats = Path(table["model"]).with_name("vecnormalize.pkl")
    if venv.norm_obs and stats.is_file():
        venv.obs_rms = VecNormalize.load(str(stats), venv.venv).obs_rms
    if table["log_std"] is not None:
        with torch.no_grad():
            model.policy.log_std.fill_(float(table["log_std"]))


class LinearRate:
    """SB3 learning-rate schedule from `start` to `end` (per gradient step) over the run's budget:
    SB3 calls it with the share of the budget still to train (1 at the start, 0 at the end)."""

    def __init__(self, start, end):
        self.start, self.end = float(start), float(end)

    def __call__(self, remaining):
        return self.end + (self.start - self.end) * remaining


def decision_gamma(cfg, path="config"):
    """gamma per decision for [algo] horizon_s (s): exp(-dt * action_repeat / horizon_s), so that
    rewards horizon_s seconds ahead weigh 1/e whatever the decision period; dt (s) is [env] dt or
    the scenario's. A config that sets gamma itself keeps it (one decision = one discount step)."""
    algo, env_cfg = cfg["algo"], cfg["env"]
    horizon = algo["horizon_s"]
    if isinstance(horizon, bool) or not isinstance(horizon, (int, float)) or not horizon > 0:
        raise ValueError(f"{path}: [algo] horizon_s must be a number > 0 s, got {horizon!r}")
    dt = float(env_cfg["dt"]) if "dt" in env_cfg else get_scenario(env_cfg.get("scenario", "random")).dt
    gamma = math.exp(-dt * env_cfg.get("action_repeat", 1) / horizon)
    if algo.get("gamma", gamma) != gamma:  # a loaded config holds the gamma it implies: loading it again is fine
        raise ValueError(f"{path}: [algo] sets both gamma and horizon_s; give one (gamma = exp(-dt * action_repeat / horizon_s))")
    return gamma


ADAPTER_KEYS = ("features", "stagger", "central_critic")  # [env] keys of the SB3 adapter (FormationSB3VecEnv), not of the scenario


def vector_envs(env_cfg, seed, curriculum_obstacles=None, residual=None):
    """The vector envs of the [env] table: one, or one per [[env.mix]] entry (each a table of
    [env] keys: scenario, num_worlds, overrides, over the [env] keys it does not set); with
    `residual` {base, scale} their actions correct that base's."""
    common = {k: v for k, v in env_cfg.items() if k not in ADAPTER_KEYS and k != "mix"}
    venvs = []
    for entry in env_cfg.get("mix") or [{}]:
        kwargs = {**common, **entry}
        if "reward" in kwargs:  # a [env.reward] table of RewardWeights fields
            kwargs["reward"] = RewardWeights(**kwargs["reward"])
        if curriculum_obstacles is not None:
            kwargs["num_obstacles"] = curriculum_obstacles
        venv = FormationVectorEnv(seed=seed, **kwargs)
        venvs.append(ResidualVectorEnv(venv, **residual) if residual else venv)
    return venvs


def make_env(env_cfg, seed, curriculum_obstacles=None, residual=None):
    """The SB3 VecEnv (VecMonitor) of the [env] worlds (`vector_envs`), trained as one."""
    venvs = vector_envs(env_cfg, seed, curriculum_obstacles, residual)
    return VecMonitor(FormationSB3VecEnv(venvs, **{k: env_cfg[k] for k in ADAPTER_KEYS if k in env_cfg}))


def new_model(algo_cfg, venv, seed, local_size=None):
    """A fresh SB3 model of the [algo] table (name, SB3 arguments, network keys) on `venv`, CPU;
    with `local_size` (central-critic rows: observation, then state) a `CentralCriticPolicy`."""
    algo = getattr(stable_baselines3, algo_cfg["name"].upper())
    kwargs = {k: v for k, v in algo_cfg.items() if k not in OUR_KEYS and k not in POLICY_KEYS}
    if "learning_rate_final" in algo_cfg:  # annealed towards the end of the budget
        kwargs["learning_rate"] = LinearRate(algo_cfg.get("learning_rate", 3e-4), algo_cfg["learning_rate_final"])
    policy_kwargs = {"net_arch": [128, 128], **{k: v for k, v in algo_cfg.items() if k in POLICY_KEYS}}
    policy = "MlpPolicy"
    if local_size is not None:
        policy, policy_kwargs["local_dim"] = CentralCriticPolicy, local_size
    return algo(policy, venv, seed=seed, device="cpu", policy_kwargs=policy_kwargs, verbose=0, **kwargs)


def rollout_size(model):
    """Robot transitions one collection of `model` adds: n_steps x robot slots for PPO, train_freq
    steps x robot slots for SAC; training budgets are whole collections."""
    steps = getattr(model, "n_steps", None)
    if steps is None:
        steps = model.train_freq.frequency if model.train_freq.unit.value == "step" else 1
    return steps * model.n_envs


def _plan(requested, stages, unit, start):
    """Cumulative robot transitions at the end of each curriculum stage (equal shares of `requested`,
    each rounded up to whole collections of `unit`), and the sentence that says so."""
    ends = [math.ceil((k + 1) * requested / len(stages) / unit) * unit for k in range(len(stages))]
    planned = max(ends[-1] - start, 0)
    text = f"{planned:,} robot transitions in {planned // unit} rollout{'s' * (planned != unit)} of {unit:,}"
    if ends[-1] != requested:
        text += f" ({requested:,} rounded up to whole rollouts)"
    idle = [n for n, b, e in zip(stages, [0] + ends[:-1], ends) if b == e > start]  # rounding left them none
    if len(stages) > 1 and idle:
        text += f"; curriculum stages with {idle} obstacles get no rollout"
    return ends, text


def _setup(cfg, out, seed, obstacles, resume):
    """The normalized VecEnv and the model (continued from OUT/model.zip with `resume`)."""
    raw = make_env(cfg["env"], seed, obstacles, cfg.get("residual"))
    if resume and (out / "vecnormalize.pkl").exists():
        venv = VecNormalize.load(str(out / "vecnormalize.pkl"), raw)
    else:
        # features are at fixed scales already; a running normalizer would only add the spikes they remove
        venv = VecNormalize(raw, norm_obs=not cfg["env"].get("features", False), norm_reward=True, clip_obs=10.0,
                            gamma=cfg["algo"].get("gamma", 0.99))
    if resume and (out / "model.zip").exists():
        model = getattr(stable_baselines3, cfg["algo"]["name"].upper()).load(str(out / "model.zip"), env=venv, device="cpu")
    else:
        model = new_model(cfg["algo"], venv, seed, raw.venv.local_size if raw.venv.central else None)
        if "init" in cfg:
            start_from(model, venv, cfg["init"], cfg["env"].get("features", 0))
    tensorboard = importlib.util.find_spec("tensorboard") is not None
    model.set_logger(configure(str(out), ["csv", "tensorboard"] if tensorboard else ["csv"]))
    return venv, model


def train(config, out, seed=None, timesteps=None, resume=False, progress=True, command=None, checkpoint_every=None):
    """Train as `config` (a TOML path or dict) says and write everything into `out`; returns the metadata
    written to OUT/config.json. `timesteps` (robot transitions, the total with `resume`) is rounded up
    to whole rollouts, said on stderr before training; the metadata's `timesteps` is the number trained
    (throughput in robot transitions per second). Snapshots every `checkpoint_every` transitions (5 a run)."""
    cfg = load_config(config)
    run = cfg["train"]
    seed = int(run.get("seed", 0)) if seed is None else seed
    requested = run.get("timesteps") if timesteps is None else timesteps
    if requested is None:
        raise ValueError("no training budget: pass timesteps or set [train] timesteps")
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    torch.set_num_threads(int(run.get("torch_threads", 1)))

    stages = run.get("curriculum_obstacles") or [None]  # obstacle counts, e.g. [0, 2, 4]: equal shares of the budget
    venv, model = _setup(cfg, out, seed, stages[0], resume)
    unit, start_steps = rollout_size(model), model.num_timesteps
    ends, plan = _plan(requested, stages, unit, start_steps)
    print(f"training {plan}", file=sys.stderr)
    algo_name = cfg["algo"]["name"].upper()
    meta = {"algorithm": algo_name, "config": cfg, "seed": seed, "timesteps_requested": requested,
            "rollout_transitions": unit, "plan": plan,
            "command": command or " ".join([os.path.basename(sys.executable), *sys.argv]),
            "versions": {"stable_baselines3": stable_baselines3.__version__, "torch": torch.__version__}}
    _write_meta(out, meta)  # written first, so that checkpoints taken on the way load as policies

    every = checkpoint_every or run.get("checkpoint_every") or math.ceil(max(ends[-1] - start_steps, 1) / 5 / unit) * unit
    evaluator = _Evaluator(out, meta, **cfg["eval"]) if "eval" in cfg else None
    bar = progress_bar(max(ends[-1] - start_steps, 0), "transition", progress, unit_scale=True)
    callbacks = [_Checkpoints(out, meta, every), MaskAbsentSlots() if algo_name == "PPO" else None,  # absent robot
                 evaluator, _Progress(bar, evaluator)]  # slots stay out of the PPO update
    warm_start = cfg.get("imitate") or cfg.get("init")
    if warm_start and model.num_timesteps == 0:
        callbacks.append(CriticWarmup(warm_start["critic_warmup"]))
    callbacks = [c for c in callbacks if c is not None]
    start, current = time.time(), 0
    with bar:
        if "imitate" in cfg and model.num_timesteps == 0 and not meta.get("imitation"):
            meta["imitation"] = imitate(model, vector_envs(cfg["env"], seed), cfg["imitate"], seed,
                                        cfg["env"].get("features", 0), bar)
            _write_meta(out, meta)
        if warm_start and evaluator is not None and model.num_timesteps == 0 and not evaluator.rows:
            evaluator.init_callback(model)
            evaluator.run(0)  # the warm-started actor's score opens the curve
        for k, obstacles in enumerate(stages):
            # A resumed run picks the curriculum up where it stopped, towards the same total budget.
            todo = math.ceil(max(ends[k] - model.num_timesteps, 0) / unit) * unit
            if todo == 0:
                continue
            if k != current:  # next curriculum stage: same normalizer and model, more obstacles
                venv.venv = make_env(cfg["env"], seed + k, obstacles, cfg.get("residual"))
                model.set_env(venv)
                current = k
            model.learn(todo, callback=callbacks, reset_num_timesteps=False, progress_bar=False)
    elapsed = time.time() - start
    eval_seconds = evaluator.seconds if evaluator else 0.0
    trained = model.num_timesteps - start_steps
    meta.update(timesteps=trained, total_timesteps=model.num_timesteps, train_seconds=elapsed, eval_seconds=eval_seconds,
                env_steps_per_second=trained / max(elapsed - eval_seconds, 1e-9))
    _snapshot(model, meta, out)
    if evaluator is not None and (not evaluator.rows or int(evaluator.rows[-1]["timesteps"]) != model.num_timesteps):
        evaluator.run(model.num_timesteps)  # the final policy's score closes the curve
    _curve(out)
    return meta


class _Progress(BaseCallback):
    """Advances a tqdm bar by each step's robot transitions; shows the mean episode return and the last score."""

    def __init__(self, bar, evaluator=None):
        super().__init__()
        self.bar, self.evaluator = bar, evaluator

    def _on_step(self):
        self.bar.update(self.training_env.num_envs)
        return True

    def _on_rollout_end(self):
        returns = [e["r"] for e in self.model.ep_info_buffer or []]
        last = self.evaluator.rows[-1]["score"] if self.evaluator and self.evaluator.rows else None
        shown = [f"ep_return {np.mean(returns):.2f}"] if returns else []
        if last not in (None, ""):  # a row read back from eval.csv holds text
            shown.append(f"score {float(last):.1f}")
        self.bar.set_postfix_str("  ".join(shown), refresh=False)


class _Periodic(BaseCallback):
    """Calls `run(timesteps)` at the first rollout start at or after each multiple of `every` robot
    transitions: there the model has learnt from every transition collected so far."""

    def __init__(self, every):
        super().__init__()
        self.every, self.next_at = int(every), None

    def _on_training_start(self):  # the first learn() call (a curriculum stage's keeps what is due)
        if self.next_at is None:
            self.next_at = (self.num_timesteps // self.every + 1) * self.every

    def _on_rollout_start(self):
        if self.num_timesteps >= self.next_at:
            self.next_at = (self.num_timesteps // self.every + 1) * self.every
            self.run(self.num_timesteps)

    def _on_step(self):
        return True


class _Checkpoints(_Periodic):
    """Snapshots OUT/checkpoints/step_N, each loadable as `sb3:OUT/checkpoints/step_N/model.zip`."""

    def __init__(self, out, meta, every):
        super().__init__(every)
        self.out, self.meta = Path(out), meta

    def run(self, timesteps):
        """Snapshot the current model."""
        _snapshot(self.model, self.meta, self.out / "checkpoints" / f"step_{timesteps}")


class _Evaluator(_Periodic):
    """Every `every` robot transitions: snapshot the model (with its normalizer and config) and
    score it with the evaluation harness on `suite`, `episodes` seeds from `seed` (kept apart
    from the seeds results are reported on); one row per evaluation in OUT/eval.csv."""

    def __init__(self, out, meta, suite="standard", episodes=1, every=5_000_000, seed=1000):
        super().__init__(every)
        self.out, self.meta = Path(out), meta
        self.suite, self.episodes, self.seed = suite, int(episodes), int(seed)
        self.rows, self.seconds, self.start = [], 0.0, time.time()
        if (self.out / "eval.csv").exists():  # a resumed run extends its curve
            self.rows = list(csv.DictReader((self.out / "eval.csv").open()))

    def run(self, timesteps):
        """Score the current model now; appends to and rewrites OUT/eval.csv."""
        t0 = time.time()
        snap = self.out / "checkpoints" / f"eval_{timesteps}"
        _snapshot(self.model, self.meta, snap)
        name = f"sb3:{snap / 'model.zip'}"
        # scored at its training decision period (harness.decision_period reads it from config.json)
        _, summary = evaluate([name], suite=self.suite, episodes=self.episodes, seed=self.seed, progress=False)
        overall = summary[name]["all"]
        row = {"timesteps": timesteps, "wall_s": round(t0 - self.start, 1), "score": overall["score"]["mean"],
               "score_ci95": overall["score"]["ci95"], **{k: overall[k]["mean"] for k in EVAL_COLUMNS[4:]}}
        self.rows.append(row)
        buf = io.StringIO()
        writer = csv.DictWriter(buf, EVAL_COLUMNS)
        writer.writeheader()
        writer.writerows(self.rows)
        atomic_write(self.out / "eval.csv", buf.getvalue())
        earlier = [float(r["score"]) for r in self.rows[:-1]]
        if row["score"] is not None and (not earlier or row["score"] > max(earlier)):
            _replace_dir(snap, self.out / "best")  # the best score so far on the evaluation seeds
        self.seconds += time.time() - t0


def _snapshot(model, meta, directory):
    """A directory that loads as a policy: model.zip, vecnormalize.pkl (the normalizer's statistics) and config.json."""
    directory.mkdir(parents=True, exist_ok=True)
    model.save(str(directory / "model.zip"))
    normalizer = model.get_vec_normalize_env()
    if normalizer is not None:
        normalizer.save(str(directory / "vecnormalize.pkl"))
    _write_meta(directory, meta)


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
    atomic_write(Path(out) / "config.json", json.dumps(meta, indent=2) + "\n")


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
    command = " ".join(["formation-env train", *(f"--{k.replace('_', '-')} {v}" for k in
                                                   ("config", "out", "seed", "timesteps", "checkpoint_every")
                                                   if (v := getattr(args, k)) is not None),
                        *(["--resume"] if args.resume else [])])
    meta = train(args.config, args.out, args.seed, args.timesteps, args.resume, command=command,
                 checkpoint_every=args.checkpoint_every)
    rounded = "" if meta["total_timesteps"] == meta["timesteps_requested"] else \
        f"; {meta['timesteps_requested']:,} asked for, in whole rollouts of {meta['rollout_transitions']:,}"
    print(f"saved {Path(args.out) / 'model.zip'} after {meta['timesteps']:,} robot transitions ({meta['total_timesteps']:,} "
          f"in all{rounded}) in {meta['train_seconds']:.0f} s ({meta['env_steps_per_second']:.0f} transitions/s)")
    return 0


def main(argv=None):
    """`python -m formation_env.training.train --config C --out D`."""
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    add_train_arguments(parser)
    return run_from_args(parser.parse_args(argv))


if __name__ == "__main__":
    sys.exit(main())
