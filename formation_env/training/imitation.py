"""Imitation warm start: behaviour cloning of a teacher policy (`reference` by default) on its
own rollouts, then DAgger rounds on the student's rollouts labelled by the teacher, into the
actor of an SB3 model, which then acts alone (no teacher at inference).

Round 0 drives the worlds with the teacher's actions; round r >= 1 with the student's mean
actions, each state labelled with what the teacher does there (Ross et al., 2011). The teacher
runs batched on the same raw observations as the env gives, so its memory follows each world,
restarts included; the student reads the network's observations (features or raw, as the PPO run
that follows). Every round adds its samples to one dataset and refits the actor on all of it.
"""

from __future__ import annotations

import time

import numpy as np
import torch

from stable_baselines3.common.callbacks import BaseCallback

from ..policies.features import env_features
from ..policies.registry import make_policy

DEFAULTS = {"teacher": "reference", "rounds": 3, "decisions": 600, "epochs": 8, "batch_size": 4096,
            "learning_rate": 1e-3, "log_std": None, "critic_warmup": 0}


def check_imitation(table, path="config"):
    """The [imitate] table with defaults filled in; unknown keys and bad values named."""
    unknown = sorted(set(table) - set(DEFAULTS))
    if unknown:
        raise ValueError(f"{path}: unknown [imitate] key(s) {unknown}; valid: {sorted(DEFAULTS)}")
    cfg = {**DEFAULTS, **table}
    check_warmup(cfg["critic_warmup"], "imitate", path)
    for key in ("rounds", "decisions", "epochs", "batch_size"):
        if isinstance(cfg[key], bool) or not isinstance(cfg[key], int) or cfg[key] < 1:
            raise ValueError(f"{path}: [imitate] {key} must be an integer >= 1, got {cfg[key]!r}")
    if not cfg["learning_rate"] > 0:
        raise ValueError(f"{path}: [imitate] learning_rate must be > 0, got {cfg['learning_rate']!r}")
    return cfg


def check_warmup(rollouts, table, path="config"):
    """A warm start's `critic_warmup` (PPO updates with the actor frozen): an integer >= 0."""
    if isinstance(rollouts, bool) or not isinstance(rollouts, int) or rollouts < 0:
        raise ValueError(f"{path}: [{table}] critic_warmup must be an integer >= 0 (rollouts), got {rollouts!r}")


def _student_input(venv, obs, use_features):
    """The network's rows (B*N, d) for raw observations (B, N, obs_dim) of `venv`, as features of
    set `use_features` (0: raw)."""
    if use_features:
        obs = env_features(venv, obs, use_features)
    return np.asarray(obs, np.float32).reshape(-1, obs.shape[-1])


def _mean_actions(model, x):
    """The actor's mean unit actions (len(x), 2) float32 for network rows x, clipped as the env clips."""
    with torch.no_grad():
        mean = model.policy.get_distribution(torch.as_tensor(x)).distribution.mean
    return np.clip(mean.numpy(), -1.0, 1.0)


def _collect(model, venvs, teachers, last, decisions, student_drives, use_features):
    """`decisions` steps of every vector env from its observations in `last` (replaced by the
    final ones): the network rows and teacher labels of present robots."""
    xs, ys = [], []
    for k, (venv, teacher) in enumerate(zip(venvs, teachers)):
        obs = last[k]
        for _ in range(decisions):
            label = teacher.act_batch(obs)
            x = _student_input(venv, obs, use_features)
            present = venv.sim.present.reshape(-1)
            xs.append(x[present])
            ys.append(label.reshape(-1, 2)[present])
            drive = _mean_actions(model, x).reshape(label.shape) if student_drives else label
            obs, *_ = venv.step(drive)
        last[k] = obs
    return np.concatenate(xs), np.concatenate(ys)


def _fit(model, x, y, cfg, rng):
    """Refit the actor's mean on (x, y) by mean squared error; returns the last epoch's mean loss."""
    policy = model.policy
    params = [*policy.mlp_extractor.policy_net.parameters(), *policy.action_net.parameters()]
    optimizer = torch.optim.Adam(params, lr=cfg["learning_rate"])
    xt, yt = torch.as_tensor(x), torch.as_tensor(y)
    loss_sum = 0.0
    for _ in range(cfg["epochs"]):
        order, loss_sum = torch.as_tensor(rng.permutation(len(x))), 0.0
        for start in range(0, len(x), cfg["batch_size"]):
            idx = order[start:start + cfg["batch_size"]]
            mean = policy.get_distribution(xt[idx]).distribution.mean
            loss = torch.mean((mean - yt[idx]) ** 2)
            optimizer.zero_grad()
            loss.backward()
            optimizer.step()
            loss_sum += loss.item() * len(idx)
    return loss_sum / len(x)


def imitate(model, venvs, cfg, seed, use_features, bar=None):
    """Behaviour cloning then DAgger of cfg["teacher"] (a `check_imitation` table) into `model`'s
    actor on the raw vector envs `venvs` (reset here with seed, seed + worlds before, ...);
    returns per-round stats {round, samples, loss, seconds}. `bar` (tqdm) counts decisions."""
    teachers = [make_policy(cfg["teacher"], v) for v in venvs]
    first, last = 0, []
    for venv, teacher in zip(venvs, teachers):
        last.append(venv.reset(seed=seed + first)[0])
        teacher.reset(seed + first)
        first += venv.num_worlds
    rng = np.random.default_rng([seed, 2])
    xs, ys, stats = [], [], []
    for r in range(cfg["rounds"]):
        t0 = time.time()
        x, y = _collect(model, venvs, teachers, last, cfg["decisions"], r > 0, use_features)
        xs.append(x)
        ys.append(y)
        loss = _fit(model, np.concatenate(xs), np.concatenate(ys), cfg, rng)
        stats.append({"round": r, "samples": int(sum(len(a) for a in xs)), "loss": loss, "seconds": time.time() - t0})
        if bar is not None:
            bar.set_postfix_str(f"imitation round {r}: loss {loss:.4f}", refresh=True)
    if cfg["log_std"] is not None:  # PPO explores from here on
        with torch.no_grad():
            model.policy.log_std.fill_(float(cfg["log_std"]))
    return stats


class CriticWarmup(BaseCallback):
    """The first `rollouts` PPO updates after imitation train the value net only: the cloned
    actor is frozen (no gradient, so the optimizer leaves it) until the critic has learned the
    returns of the policy it judges, whose advantages would otherwise be noise that undoes the
    clone."""

    def __init__(self, rollouts):
        super().__init__()
        self.left = int(rollouts)

    def _actor(self):
        policy = self.model.policy
        return [*policy.mlp_extractor.policy_net.parameters(), *policy.action_net.parameters(), policy.log_std]

    def _on_training_start(self):
        for p in self._actor():
            p.requires_grad_(self.left == 0)

    def _on_rollout_end(self):
        self.left = max(self.left - 1, 0)  # this rollout's update is the last frozen one when left reaches 0

    def _on_rollout_start(self):
        if self.left == 0:
            for p in self._actor():
                p.requires_grad_(True)

    def _on_step(self):
        return True
