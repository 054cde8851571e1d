"""Train one shared PPO policy for every robot with RLlib, on our `parallel_env` through RLlib's
PettingZoo wrapper: the route for training runs that outgrow one machine (point `ray.init` at a
cluster and raise `--env-runners`).

    python baselines/rllib_ppo.py --iterations 50 --scenario paper_obstacles --out baselines/rllib_run

Needs the `rllib` extra (ray[rllib]; it pins gymnasium 1.2.2, which pettingzoo and SB3 accept).
RLlib's wrapper reads the agent list at reset, so scenarios where robots join later are not
supported on this route; use the SB3 adapter (formation_env.envs.sb3_vec) for those.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

ENV_NAME = "formation_env_parallel"


def build_config(scenario, env_runners=0, seed=0, batch=800, max_cycles=None):
    """The PPOConfig: one policy "shared" for every robot (parameter sharing)."""
    from ray.rllib.algorithms.ppo import PPOConfig
    from ray.rllib.core.rl_module.multi_rl_module import MultiRLModuleSpec
    from ray.rllib.core.rl_module.rl_module import RLModuleSpec
    from ray.rllib.env.wrappers.pettingzoo_env import ParallelPettingZooEnv
    from ray.tune.registry import register_env

    import formation_env

    register_env(ENV_NAME, lambda cfg: ParallelPettingZooEnv(
        formation_env.parallel_env(cfg["scenario"], max_cycles=cfg.get("max_cycles"))))
    return (
        PPOConfig()
        .environment(ENV_NAME, env_config={"scenario": scenario, "max_cycles": max_cycles})
        .multi_agent(policies={"shared"}, policy_mapping_fn=lambda agent_id, *args, **kwargs: "shared")
        .rl_module(rl_module_spec=MultiRLModuleSpec(rl_module_specs={"shared": RLModuleSpec()}))
        .env_runners(num_env_runners=env_runners)
        .training(train_batch_size_per_learner=batch, minibatch_size=min(batch, 256), num_epochs=2, lr=3e-4)
        .debugging(seed=seed)
    )


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--scenario", default="paper_obstacles")
    parser.add_argument("--iterations", type=int, default=50)
    parser.add_argument("--env-runners", type=int, default=0, help="0: sample in the driver process")
    parser.add_argument("--max-cycles", type=int, default=None)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--out", default=None, help="checkpoint directory")
    args = parser.parse_args(argv)

    import ray

    ray.init(num_cpus=max(1, args.env_runners + 1), include_dashboard=False, ignore_reinit_error=True)
    try:
        algo = build_config(args.scenario, args.env_runners, args.seed, max_cycles=args.max_cycles).build_algo()
        history = []
        for i in range(args.iterations):
            result = algo.train()
            ret = result.get("env_runners", {}).get("episode_return_mean")
            history.append({"iteration": i + 1, "episode_return_mean": ret,
                            "env_steps": result.get("num_env_steps_sampled_lifetime")})
            print(f"iteration {i + 1}/{args.iterations}: episode return {ret}", file=sys.stderr)
        if args.out:
            out = Path(args.out)
            out.mkdir(parents=True, exist_ok=True)
            algo.save_to_path(str(out.resolve() / "checkpoint"))
            (out / "history.json").write_text(json.dumps(history, indent=2) + "\n")
        algo.stop()
    finally:
        ray.shutdown()
    return history


if __name__ == "__main__":
    main()
