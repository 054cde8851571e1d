"""Throughput benchmarks of formation_env (issue 5): `python -m benchmarks [--quick]`.

Every number is the median over `repeats` timed runs of `steps` steps each. Random actions are
drawn before timing; resets happen before each run and are not timed (except in the reset
case itself). One agent-step is one robot advanced by one step; one env-step is one call to
`step`. The results go to a table on stdout, a JSON file and a scaling plot; see README.md.
"""

from __future__ import annotations

import contextlib
import io
import json
import os
import platform
import statistics
import sys
import time
import warnings

import numpy as np

import formation_env
import numba
from formation_env.scenarios import FormationSpec, RobotSpec, Scenario, StructureSpec, TrajectorySpec

PARALLEL_N = (3, 4, 8, 16)
PARALLEL_M = (0, 4, 16)
VECTOR_B = (1, 32, 1024, 8192)
VECTOR_NM = ((4, 4), (4, 10), (10, 4), (10, 10))
SCALING_B = (1, 8, 32, 128, 512, 1024, 2048, 4096, 8192)
# Training configs whose PPO collection rate is measured (issue 6), from the repository root.
SB3_CONFIGS = ("baselines/configs/ppo_random4.toml", "baselines/configs/ppo_residual_apf4.toml")

# Goals of issue 5, as (key, description, how to get the measured value, target, kind).
PEER_MPE2 = 13.6e3  # MPE2 simple_formation_v1, agent-steps/s on this machine (issue 5)
PEER_VMAS_NAV = 0.49e6  # VMAS navigation 4 agents, 1024 envs
PEER_VMAS_NAV10 = 0.17e6  # VMAS navigation 10 agents, 1024 envs
# The issue's figures of the peers this benchmark runs as the issue did (the same env, in MPE2's
# newest version of it, with as many agents): how fast a run's machine is against the issue's,
# for the goals in absolute units.
ISSUE_PEERS = {"mpe2_simple_formation_v1": PEER_MPE2, "mpe2_simple_spread_v3": 8.3e3,
               "vmas_navigation_10_agents_1024_envs": PEER_VMAS_NAV10}


# --- timing helpers ----------------------------------------------------------------------
def _median_time(run, repeats, setup=None):
    """Median wall time (s) of `run()` over `repeats` calls, `setup()` untimed before each."""
    times = []
    for _ in range(repeats):
        if setup is not None:
            setup()
        t0 = time.perf_counter()
        run()
        times.append(time.perf_counter() - t0)
    return statistics.median(times), times


def _rate(count, seconds):
    return count / seconds if seconds > 0 else float("inf")


# --- formation_env -----------------------------------------------------------------------
def grid_scenario(num_robots, spacing=0.3):
    """An explicit scenario with `num_robots` robots on a square grid behind a polygon formation
    (the random scenario's start box cannot hold 64 robots with its min_separation)."""
    side = int(np.ceil(np.sqrt(num_robots)))
    robots = [RobotSpec(x=-1.0 - spacing * (i % side), y=spacing * (i // side - (side - 1) / 2), heading=0.0)
              for i in range(num_robots)]
    formation = FormationSpec(shape="polygon", num_nodes=num_robots, spacing=0.25)
    structure = StructureSpec(trajectory=TrajectorySpec(kind="line", speed=0.042), formation=formation)
    return Scenario(name=f"grid{num_robots}", robots=robots, structure=structure, observed_robots=4, observed_obstacles=4)


def _windows(step, steps, repeats, warmup):
    """Median seconds per step over `repeats` consecutive windows of `steps` calls of
    step(k), after `warmup` untimed calls; k counts calls from the start of the episode."""
    return _interleaved([step], steps, repeats, warmup)[0]


def _interleaved(steppers, steps, repeats, warmup):
    """`_windows` for several step(k) at once, their windows taken in turn (the order reversed
    every round), each on the same k: the medians come from the same seconds of the machine's
    drifting speed. With several, each window begins with one untimed call (on k = its first):
    the other's window leaves the caches cold, which the first call of a small batch would pay
    for and no steady run does. Returns the median seconds per step of each."""
    for k in range(warmup):
        for step in steppers:
            step(k)
    per = [[] for _ in steppers]
    for r in range(repeats):
        start = warmup + r * steps
        for e in (range(len(steppers)) if r % 2 == 0 else reversed(range(len(steppers)))):
            if len(steppers) > 1:
                steppers[e](start)
            t0 = time.perf_counter()
            for k in range(start, start + steps):
                steppers[e](k)
            per[e].append((time.perf_counter() - t0) / steps)
    return [statistics.median(p) for p in per]


def bench_parallel(n, m, steps, repeats, scenario=None, warmup=10):
    """parallel_env full step (dict in, five dicts out) for N robots, M obstacles, one world.

    One episode: reset (untimed), `warmup` steps, then `repeats` windows of `steps` steps."""
    env = formation_env.parallel_env(scenario or "random", **({} if scenario else {"num_robots": n, "num_obstacles": m}))
    total = warmup + steps * repeats
    if total >= env.max_cycles:
        raise ValueError(f"{total} steps do not fit in one episode of {env.max_cycles}")
    env.reset(seed=0)
    agents = list(env.possible_agents)
    acts = np.random.default_rng(0).uniform(-1, 1, (total, len(agents), 2)).astype(np.float32)
    batches = [{a: acts[k, i] for i, a in enumerate(agents)} for k in range(total)]
    per = _windows(lambda k: env.step(batches[k]), steps, repeats, warmup)
    return {"N": n, "M": m, "us_per_step": per * 1e6, "env_steps_per_s": 1 / per, "agent_steps_per_s": n / per,
            "warmup_steps": warmup}


def bench_vector(b, n, m, steps, repeats, warmup=10):
    """Vector env step (validation, physics, observations, info) for B worlds of N x M.

    One episode per world: reset (timed separately), `warmup` steps, then `repeats` windows of
    `steps` steps (no world reaches its end inside, so no auto-reset is timed)."""
    step, reset_s = _vector_stepper(b, n, m, warmup + steps * repeats)
    per = _windows(step, steps, repeats, warmup)
    return {"B": b, "N": n, "M": m, "ms_per_step": per * 1e3, "agent_steps_per_s": b * n / per,
            "env_steps_per_s": b / per, "reset_s": reset_s, "warmup_steps": warmup}


def _vector_stepper(b, n, m, total):
    """step(k) of a reset vector env of B worlds of N x M under random actions, and the reset's
    seconds."""
    env = formation_env.vector_env("random", num_worlds=b, seed=0, num_robots=n, num_obstacles=m)
    t0 = time.perf_counter()
    env.reset()
    reset_s = time.perf_counter() - t0
    acts = np.random.default_rng(0).uniform(-1, 1, (min(total, 64), b, n, 2)).astype(np.float32)
    return (lambda k: env.step(acts[k % len(acts)])), reset_s


def bench_vector_pair(b, ref_b, n, m, steps, repeats, warmup=10, floor=False):
    """agent-steps/s of the vector env at B worlds and, windows interleaved with it on the same
    episode steps (`_interleaved`), of the env at ref_b worlds, or with floor=True of the
    bare-numpy floor at B: one paired round that the machine's drift cannot split."""
    total = warmup + steps * repeats
    ours = _vector_stepper(b, n, m, total)[0]
    ref = _floor_stepper(b, n, m, total) if floor else _vector_stepper(ref_b, n, m, total)[0]
    per = _interleaved([ours, ref], steps, repeats, warmup)
    return b * n / per[0], (b if floor else ref_b) * n / per[1]


def bench_reset(b, n, m, repeats):
    """Vector env reset: B random layouts drawn, validated-by-construction and stacked."""
    env = formation_env.vector_env("random", num_worlds=b, seed=0, num_robots=n, num_obstacles=m)
    t, _ = _median_time(env.reset, repeats)
    return {"B": b, "N": n, "M": m, "reset_s": t, "us_per_world": t / b * 1e6}


def memory_per_world(b, n, m, scenario=None):
    """Bytes per world held by the Simulation and its World arrays (the neighbour grid, world._grid,
    too) after a reset and a step, of `random` with n robots and m obstacles or of `scenario`."""
    env = formation_env.vector_env(scenario or "random", num_worlds=b, seed=0,
                                   **({} if scenario else {"num_robots": n, "num_obstacles": m}))
    env.reset()
    env.step(np.zeros((b, n, 2), np.float32))
    sim = env.sim
    by_array = {}

    def add(name, value):
        if isinstance(value, dict):  # caches kept in dicts (radius sums, masks)
            for key, item in value.items():
                add(f"{name}[{key!r}]", item)
        elif isinstance(value, (tuple, list)):
            for i, item in enumerate(value):
                add(f"{name}[{i}]", item)
        elif isinstance(value, np.ndarray) and value.ndim and b in (value.shape[0], value.shape[-1]):
            by_array[name] = value.nbytes  # per-world arrays, batch-first or batch-last

    for owner, prefix in ((sim, "sim."), (sim.world, "world.")):
        for name, value in vars(owner).items():
            add(prefix + name, value)
    if hasattr(sim.world, "geometry"):  # the per-step geometry cache (absent in older versions)
        geometry = sim.world.geometry()
        for name in geometry.__dataclass_fields__:
            by_array["world.geometry." + name] = getattr(geometry, name).nbytes
    total = sum(by_array.values())
    return {"B": b, "N": n, "M": m, "bytes_per_world": total / b, "total_bytes": total,
            "by_array": dict(sorted(by_array.items(), key=lambda kv: -kv[1]))}


# --- bare numpy floor --------------------------------------------------------------------
def _floor_step(pose, act, dt, obstacles, r, r_obs):
    """Unicycle step (Euler) plus robot-robot and robot-obstacle overlap masks: the least any
    batched simulator of these bodies must do per step. pose (B, N, 3), act (B, N, 2)."""
    v = 0.5 * (act[..., 0] + 1.0) * 0.15
    w = act[..., 1] * 4.0
    th = pose[..., 2]
    pose[..., 0] += v * np.cos(th) * dt
    pose[..., 1] += v * np.sin(th) * dt
    pose[..., 2] = th + w * dt
    x, y = pose[..., 0], pose[..., 1]
    dx = x[:, :, None] - x[:, None, :]
    dy = y[:, :, None] - y[:, None, :]
    hit_rr = dx * dx + dy * dy < (2 * r) ** 2
    ox = x[:, :, None] - obstacles[:, None, :, 0]
    oy = y[:, :, None] - obstacles[:, None, :, 1]
    hit_ro = ox * ox + oy * oy < (r + r_obs) ** 2
    return hit_rr, hit_ro


def bench_floor_vector(b, n, m, steps, repeats):
    """The bare-numpy floor's agent-steps/s at B worlds of N x M (median of `repeats` windows)."""
    per = _windows(_floor_stepper(b, n, m, steps), steps, repeats, 0)
    return {"B": b, "N": n, "M": m, "ms_per_step": per * 1e3, "agent_steps_per_s": b * n / per}


def _floor_stepper(b, n, m, steps):
    """step(k) of the floor: `_floor_step` on B random worlds, under `steps` random actions."""
    rng = np.random.default_rng(0)
    pose = rng.uniform(-1, 1, (b, n, 3))
    obstacles = rng.uniform(-1, 1, (b, m, 2))
    acts = rng.uniform(-1, 1, (steps, b, n, 2)).astype(np.float32)
    return lambda k: _floor_step(pose, acts[k % steps], 0.05, obstacles, 0.065, 0.07)


def bench_floor_parallel(n, m, steps, repeats):
    """The floor with PettingZoo-style plumbing: an action dict in, five dicts out."""
    rng = np.random.default_rng(0)
    pose = rng.uniform(-1, 1, (1, n, 3))
    obstacles = rng.uniform(-1, 1, (1, m, 2))
    agents = [f"robot_{i}" for i in range(n)]
    acts = rng.uniform(-1, 1, (steps, n, 2)).astype(np.float32)
    batches = [{a: acts[k, i] for i, a in enumerate(agents)} for k in range(steps)]

    def run():
        for k in range(steps):
            act = np.array([batches[k][a] for a in agents])[None]
            hit_rr, hit_ro = _floor_step(pose, act, 0.05, obstacles, 0.065, 0.07)
            obs = pose[0].astype(np.float32)
            rew = (-(hit_rr.sum(-1) + hit_ro.sum(-1))[0]).tolist()
            _ = ({a: obs[i] for i, a in enumerate(agents)}, {a: rew[i] for i, a in enumerate(agents)},
                 dict.fromkeys(agents, False), dict.fromkeys(agents, False), {a: {} for a in agents})

    t, _ = _median_time(run, repeats)
    per = t / steps
    return {"N": n, "M": m, "us_per_step": per * 1e6, "agent_steps_per_s": n / per}


# --- peers -------------------------------------------------------------------------------
def _quiet():
    return contextlib.redirect_stdout(io.StringIO())


def bench_mpe2(name, steps, repeats):
    """An MPE2 parallel env (PettingZoo, one world), random actions, agent-steps/s. `name`
    like "simple_formation_v1"; a newer version of the same env is taken when mpe2 renamed it
    (mpe2 1.2 ships simple_formation_v2 and simple_spread_v4), and reported as "module"."""
    try:
        with _quiet(), warnings.catch_warnings():
            warnings.simplefilter("ignore")
            import importlib
            import pkgutil

            import mpe2

            base = name.rsplit("_v", 1)[0]
            versions = sorted((int(m.name.rsplit("_v", 1)[1]), m.name) for m in pkgutil.iter_modules(mpe2.__path__)
                              if m.name.rsplit("_v", 1)[0] == base and m.name.rsplit("_v", 1)[-1].isdigit())
            if not versions:
                raise ImportError(f"no {base}_v* in mpe2 {getattr(mpe2, '__version__', '?')}")
            module = importlib.import_module(f"mpe2.{versions[-1][1]}")
    except Exception as err:  # noqa: BLE001 - any import failure means "not available"
        return {"skipped": f"mpe2 not importable ({type(err).__name__}: {err}); pip install --no-deps mpe2 (see README)"}
    env = module.parallel_env(max_cycles=steps + 5, continuous_actions=True)
    env.reset(seed=0)
    agents = list(env.agents)
    spaces = {a: env.action_space(a) for a in agents}
    rng = np.random.default_rng(0)
    batches = [{a: rng.uniform(spaces[a].low, spaces[a].high).astype(np.float32) for a in agents} for _ in range(steps)]

    def run():
        for k in range(steps):
            env.step(batches[k])

    t, _ = _median_time(run, repeats, setup=lambda: env.reset(seed=0))
    per = t / steps
    return {"module": module.__name__, "agents": len(agents), "us_per_step": per * 1e6, "agent_steps_per_s": len(agents) / per}


def bench_vmas(name, num_envs, steps, repeats, **kwargs):
    """A VMAS scenario on CPU with `num_envs` worlds, random actions, agent-steps/s."""
    try:
        with _quiet(), warnings.catch_warnings():
            warnings.simplefilter("ignore")
            import torch
            import vmas
    except Exception as err:  # noqa: BLE001
        return {"skipped": f"vmas not importable ({type(err).__name__}: {err}); pip install vmas (needs torch)"}
    with _quiet(), warnings.catch_warnings():
        warnings.simplefilter("ignore")
        env = vmas.make_env(name, num_envs=num_envs, device="cpu", continuous_actions=True, seed=0, **kwargs)
        env.reset()
    n = len(env.agents)
    g = torch.Generator().manual_seed(0)
    acts = [[torch.rand(num_envs, env.get_agent_action_size(a), generator=g) * 2 - 1 for a in env.agents] for _ in range(steps)]

    def run():
        with torch.no_grad():
            for k in range(steps):
                env.step(acts[k])

    t, _ = _median_time(run, repeats, setup=env.reset)
    per = t / steps
    return {"agents": n, "num_envs": num_envs, "torch_threads": torch.get_num_threads(), "ms_per_step": per * 1e3,
            "agent_steps_per_s": n * num_envs / per}


def bench_reference_policy(b, steps, repeats, n=4, m=4):
    """The reference controller's act_batch on vector-env observations (robot-steps/s), and the
    env step and act_batch together (a closed loop, robot-steps/s)."""
    from formation_env.policies import make_policy

    env = formation_env.vector_env("random", num_worlds=b, seed=0, num_robots=n, num_obstacles=m)
    policy = make_policy("reference", env)
    obs, _ = env.reset()
    frames = []
    for _ in range(steps):  # real observations, recorded first so that only act_batch is timed
        frames.append(obs)
        obs, *_ = env.step(policy.act_batch(obs))

    def act():
        policy.reset()
        for o in frames:
            policy.act_batch(o)

    def loop():
        o = obs
        for _ in range(steps):
            o, *_ = env.step(policy.act_batch(o))

    per = _median_time(act, repeats)[0] / steps
    per_loop = _median_time(loop, repeats)[0] / steps
    return {"B": b, "N": n, "M": m, "ms_per_call": per * 1e3, "robot_steps_per_s": b * n / per,
            "env_plus_reference_robot_steps_per_s": b * n / per_loop}


def bench_sb3_collection(config, steps_per_env, repeats):
    """PPO on the training vector env of `config` (a baselines/configs file): SB3's rollout
    collection (env steps, policy forward passes, buffer writes) and one update, timed apart.
    Robot transitions per second; {"skipped": why} when stable-baselines3 is not installed."""
    try:
        import torch
        from stable_baselines3.common.callbacks import CallbackList
        from stable_baselines3.common.vec_env import VecNormalize

        from formation_env.training.train import load_config, make_env, new_model
    except ImportError as err:
        return {"skipped": f"needs the rl extra ({err})"}
    cfg = load_config(config)
    torch.set_num_threads(int(cfg["train"].get("torch_threads", 1)))
    venv = VecNormalize(make_env(cfg["env"], 0, cfg["train"].get("curriculum_obstacles", [None])[0], cfg.get("residual")))
    model = new_model({**cfg["algo"], "n_steps": steps_per_env}, venv, seed=0)
    _, callback = model._setup_learn(10**9, CallbackList([]))
    callback.on_training_start(locals(), globals())

    def collect():
        model.collect_rollouts(model.env, callback, model.rollout_buffer, n_rollout_steps=steps_per_env)

    t_collect = _median_time(collect, repeats)[0]
    t_update = _median_time(model.train, max(1, repeats // 2))[0]
    transitions = steps_per_env * venv.num_envs
    return {"config": str(config), "sub_envs": venv.num_envs, "steps_per_env": steps_per_env,
            "residual": bool(cfg.get("residual")), "collection_steps_per_s": transitions / t_collect,
            "update_s": t_update, "end_to_end_steps_per_s": transitions / (t_collect + t_update)}


# --- the whole run -----------------------------------------------------------------------
def _plan(quick, tiny):
    if tiny:  # the smoke test: seconds, not minutes
        return dict(par_n=(3,), par_m=(0, 4), vec_b=(1, 8), vec_nm=((4, 4),), scaling_b=(1, 8), par_steps=20,
                    vec_steps=5, repeats=2, reset_b=8, mem_b=8, big_n=8, peer_envs=8, mid_b=8, mid_warmup=20, floor_b=8,
                    sb3_configs=SB3_CONFIGS[1:], sb3_steps=8, pair_rounds=1)
    if quick:
        return dict(par_n=(3, 4, 8), par_m=(0, 4), vec_b=(1, 32, 1024), vec_nm=((4, 4), (10, 10)),
                    scaling_b=(1, 32, 256, 1024), par_steps=100, vec_steps=10, repeats=3, reset_b=256, mem_b=1024,
                    big_n=64, peer_envs=1024, mid_b=1024, mid_warmup=200, floor_b=1024,
                    sb3_configs=SB3_CONFIGS[:1], sb3_steps=32, pair_rounds=2)
    return dict(par_n=PARALLEL_N, par_m=PARALLEL_M, vec_b=VECTOR_B, vec_nm=VECTOR_NM, scaling_b=SCALING_B,
                par_steps=150, vec_steps=20, repeats=7, reset_b=1024, mem_b=8192, big_n=64, peer_envs=1024,
                mid_b=1024, mid_warmup=200, floor_b=1024, sb3_configs=SB3_CONFIGS, sb3_steps=128, pair_rounds=5)


def run(quick=False, tiny=False, peers=True, log=print):
    """Run every benchmark and return the results dict (see README.md for the fields)."""
    p = _plan(quick, tiny)
    reps = p["repeats"]
    res = {"meta": {"python": sys.version.split()[0], "numpy": np.__version__, "platform": platform.platform(),
                    "processor": platform.processor() or platform.machine(), "cpus": os.cpu_count(),
                    "load_avg_start": os.getloadavg(), "quick": quick, "tiny": tiny, "repeats": reps,
                    "parallel_steps": p["par_steps"], "vector_steps": p["vec_steps"],
                    "engine": f"numba {numba.__version__} kernels",
                    "started": time.strftime("%Y-%m-%d %H:%M:%S")}}
    log(f"formation_env benchmarks ({'tiny' if tiny else 'quick' if quick else 'full'}), median of {reps} runs, "
        f"engine: {res['meta']['engine']}")

    res["parallel"] = []
    for n in p["par_n"]:
        for m in p["par_m"]:
            r = bench_parallel(n, m, p["par_steps"], reps)
            res["parallel"].append(r)
            log(f"  parallel N={n:2d} M={m:2d}: {r['us_per_step']:8.1f} us/step {r['agent_steps_per_s'] / 1e3:8.1f} k agent-steps/s")
    big = bench_parallel(p["big_n"], 0, max(p["par_steps"] // 2, 10), reps, scenario=grid_scenario(p["big_n"]))
    res["parallel_big"] = big
    log(f"  parallel N={big['N']} (grid, one world): {big['env_steps_per_s']:8.0f} env-steps/s")

    res["vector"] = []
    for b in p["vec_b"]:
        for n, m in p["vec_nm"]:
            r = bench_vector(b, n, m, p["vec_steps"] if b > 1 else p["par_steps"], reps)  # B > 1: the same steps
            res["vector"].append(r)
            log(f"  vector B={b:5d} N={n:2d} M={m:2d}: {r['ms_per_step']:9.3f} ms/step {r['agent_steps_per_s'] / 1e6:7.3f} M agent-steps/s")
    # The same later in the episode: robots then touch far more often (more overlap resolving).
    res["vector_mid_episode"] = []
    for n, m in p["vec_nm"]:
        r = bench_vector(p["mid_b"], n, m, p["vec_steps"], reps, warmup=p["mid_warmup"])
        res["vector_mid_episode"].append(r)
        log(f"  vector B={r['B']:5d} N={n:2d} M={m:2d} after {r['warmup_steps']} steps: {r['ms_per_step']:9.3f} ms/step "
            f"{r['agent_steps_per_s'] / 1e6:7.3f} M agent-steps/s")
    res["scaling"] = []
    for b in p["scaling_b"]:
        # The same episode steps for every B: robots touch more as an episode goes on, so
        # shorter windows for larger B would time them on easier steps.
        r = bench_vector(b, 4, 4, p["vec_steps"], reps)
        res["scaling"].append(r)
    log("  scaling 4x4: " + ", ".join(f"B={r['B']}: {r['agent_steps_per_s'] / 1e6:.3f}M" for r in res["scaling"]))

    res["reset"] = [bench_reset(p["reset_b"], 4, 4, max(2, reps // 2)), bench_reset(p["reset_b"], 10, 10, max(2, reps // 2))]
    for r in res["reset"]:
        log(f"  reset B={r['B']} N={r['N']} M={r['M']}: {r['reset_s']:.3f} s ({r['us_per_world']:.0f} us/world)")
    res["memory"] = memory_per_world(p["mem_b"], 4, 4)
    log(f"  memory B={p['mem_b']} 4x4: {res['memory']['bytes_per_world']:.0f} bytes/world")
    from .swarm import swarm_table  # issue 23; it uses memory_per_world from here

    res["swarm"] = swarm_table(quick, peers, log, sizes=[(1, 32)] if tiny else None)

    res["floor"] = {"parallel": bench_floor_parallel(4, 4, p["par_steps"], reps),
                    "vector": [bench_floor_vector(p["floor_b"], n, m, p["vec_steps"], reps) for n, m in p["vec_nm"]]}
    log(f"  floor parallel 4x4 (dict plumbing): {res['floor']['parallel']['agent_steps_per_s'] / 1e3:.1f} k agent-steps/s")
    for r in res["floor"]["vector"]:
        log(f"  floor vector B={r['B']} N={r['N']} M={r['M']}: {r['agent_steps_per_s'] / 1e6:.3f} M agent-steps/s")

    res["peers"] = {}
    if peers:
        ne = p["peer_envs"]
        for key, fn in (("mpe2_simple_formation_v1", lambda: bench_mpe2("simple_formation_v1", p["par_steps"], reps)),
                        ("mpe2_simple_spread_v3", lambda: bench_mpe2("simple_spread_v3", p["par_steps"], reps)),
                        (f"vmas_navigation_4_agents_{ne}_envs", lambda: bench_vmas("navigation", ne, p["vec_steps"], reps, n_agents=4)),
                        (f"vmas_navigation_10_agents_{ne}_envs", lambda: bench_vmas("navigation", ne, p["vec_steps"], reps, n_agents=10)),
                        (f"vmas_flocking_{ne}_envs", lambda: bench_vmas("flocking", ne, p["vec_steps"], reps))):
            try:
                r = fn()
            except Exception as err:  # noqa: BLE001 - a peer failing must not stop the run
                r = {"skipped": f"failed: {type(err).__name__}: {err}"}
            res["peers"][key] = r
            log(f"  peer {key}: " + (r["skipped"] if "skipped" in r else f"{r['agent_steps_per_s'] / 1e3:.1f} k agent-steps/s"))
    else:
        res["peers"]["skipped"] = "peers disabled (--no-peers)"
    res["reference_policy"] = []
    for b in p["vec_b"]:
        for n, m in p["vec_nm"]:
            r = bench_reference_policy(b, max(5, p["vec_steps"] if b <= 1024 else p["vec_steps"] // 4), reps, n, m)
            res["reference_policy"].append(r)
            log(f"  reference policy B={b:5d} N={n:2d} M={m:2d}: act_batch {r['robot_steps_per_s'] / 1e6:7.3f} M robot-steps/s, "
                f"with the env {r['env_plus_reference_robot_steps_per_s'] / 1e6:7.3f} M")
    res["sb3_collection"] = []
    for config in p["sb3_configs"]:
        r = bench_sb3_collection(config, p["sb3_steps"], max(2, reps // 2))
        res["sb3_collection"].append(r)
        log(f"  SB3 PPO {config}: " + (r["skipped"] if "skipped" in r else
            f"collection {r['collection_steps_per_s'] / 1e3:.1f} k steps/s, update {r['update_s']:.2f} s, "
            f"end to end {r['end_to_end_steps_per_s'] / 1e3:.1f} k steps/s"))
    res["paired"] = paired_ratios(p, reps, peers and "skipped" not in res["peers"], log)
    res["goals"] = goals(res)
    res["meta"]["load_avg_end"] = os.getloadavg()
    log(format_goals(res["goals"]))
    return res


def paired_ratios(p, repeats, peers, log=print):
    """Each goal's ratio (ours / the peer, floor or larger B it is measured against) from
    `p["pair_rounds"]` pairs measured back to back, ours first. A shared machine's speed drifts
    within minutes, so two figures taken minutes apart in one run do not make a ratio; within a
    pair (seconds) the drift mostly cancels; the vector env's pairs with its floor and with
    larger B go further and interleave their windows (`bench_vector_pair`). Returns {name:
    {"ours": [...], "ref": [...], "ratios": [...], "ratio": median}}, agent-steps/s."""
    ps, vs, ne = p["par_steps"], p["vec_steps"], p["peer_envs"]
    big = max(p["vec_b"])
    vector = lambda b, n, m: bench_vector(b, n, m, vs, repeats)["agent_steps_per_s"]  # noqa: E731
    # A pair is (ours, ref), two calls measured back to back, or one call giving both.
    pairs = {
        "parallel_vs_floor": (lambda: bench_parallel(4, 4, ps, repeats)["agent_steps_per_s"],
                              lambda: bench_floor_parallel(4, 4, ps, repeats)["agent_steps_per_s"]),
        "vector_vs_floor": lambda: bench_vector_pair(p["floor_b"], p["floor_b"], 4, 4, vs, repeats, floor=True),
    }
    # The band: B = 32 paired with each B of the sweep from 1024 up (the goal holds over the range).
    band = {min(1024, big), big} | {b for b in p["scaling_b"] if min(1024, big) <= b <= big}
    for b in sorted(band - {32}) if 32 in p["vec_b"] else ():
        pairs[f"b32_vs_b{b}"] = lambda b=b: bench_vector_pair(32, b, 4, 4, vs, repeats)
    if peers:
        rate = "agent_steps_per_s"  # a skipped peer's dict has none: the pair is dropped
        pairs["parallel_vs_mpe2"] = (pairs["parallel_vs_floor"][0],
                                     lambda: bench_mpe2("simple_formation_v1", ps, repeats).get(rate))
        pairs["vector_vs_vmas"] = (lambda: vector(ne, 4, 4),
                                   lambda: bench_vmas("navigation", ne, vs, repeats, n_agents=4).get(rate))
        pairs["vector10_vs_vmas10"] = (lambda: vector(ne, 10, 10),
                                       lambda: bench_vmas("navigation", ne, vs, repeats, n_agents=10).get(rate))

    def guarded(ref):
        try:
            return ref()
        except Exception:  # noqa: BLE001 - a peer failing must not stop the run
            return None

    out = {}
    for name, pair in pairs.items():
        if callable(pair):
            rows = [pair() for _ in range(p["pair_rounds"])]
        else:
            rows = [(pair[0](), guarded(pair[1])) for _ in range(p["pair_rounds"])]
        if any(r is None for _, r in rows):  # a peer that failed or is missing
            continue
        ratios = [a / b for a, b in rows]
        out[name] = {"ours": [a for a, _ in rows], "ref": [b for _, b in rows], "ratios": ratios,
                     "ratio": statistics.median(ratios)}
        log(f"  paired {name}: ratio {out[name]['ratio']:.3f} (rounds {', '.join(f'{r:.3f}' for r in ratios)})")
    return out


def _find(rows, **key):
    for r in rows:
        if all(r.get(k) == v for k, v in key.items()):
            return r
    return None


def machine_speed(res):
    """This run's machine against the issue's: the median over ISSUE_PEERS measured in res of
    measured / issue agent-steps/s (0.2: five times slower), or None without them. A median,
    so that one peer caught in a slow or fast phase of a drifting machine (MPE2's Python loops
    most of all) does not set it alone."""
    ratios = [res["peers"][k]["agent_steps_per_s"] / v for k, v in ISSUE_PEERS.items()
              if res.get("peers", {}).get(k, {}).get("agent_steps_per_s")]
    return statistics.median(ratios) if ratios else None


def goals(res):
    """The issue-5 goals as rows {goal, measured, target, ratio, met} (ratio = measured/target)."""
    out = []

    paired = res.get("paired", {})

    def add(goal, measured, target, pair=None, factor=1.0):
        """A goal row; with `pair` (a key of res["paired"]) measured, target and ratio come from
        the paired rounds (medians; target = factor x the reference)."""
        if pair in paired:
            q = paired[pair]
            measured, target = statistics.median(q["ours"]), factor * statistics.median(q["ref"])
            ratio = q["ratio"] / factor
        elif measured is None or target is None:
            out.append({"goal": goal, "measured": None, "target": target, "ratio": None, "met": None})
            return
        else:
            ratio = measured / target
        out.append({"goal": goal, "measured": measured, "target": target, "ratio": ratio, "met": ratio >= 1.0,
                    "paired": pair in paired})

    par = _find(res["parallel"], N=4, M=4)
    peers = res.get("peers", {})
    mpe = peers.get("mpe2_simple_formation_v1", {}).get("agent_steps_per_s") or PEER_MPE2
    floor_p = res["floor"]["parallel"]["agent_steps_per_s"]
    add("parallel 4x4 >= 4x MPE2 simple_formation_v1 (agent-steps/s)", par and par["agent_steps_per_s"], 4 * mpe,
        "parallel_vs_mpe2", 4.0)
    add("parallel 4x4 within 3x of bare numpy + dict plumbing", par and par["agent_steps_per_s"], floor_p / 3,
        "parallel_vs_floor", 1 / 3)
    vec4 = _find(res["vector"], B=1024, N=4, M=4)
    # A VMAS number counts only when measured at the same 1024 worlds; else the issue's figure.
    nav = peers.get("vmas_navigation_4_agents_1024_envs", {}).get("agent_steps_per_s") or PEER_VMAS_NAV
    nav10 = peers.get("vmas_navigation_10_agents_1024_envs", {}).get("agent_steps_per_s") or PEER_VMAS_NAV10
    floor4 = _find(res["floor"]["vector"], N=4, M=4)
    add("vector 1024x4x4 >= 5x VMAS navigation", vec4 and vec4["agent_steps_per_s"], 5 * nav, "vector_vs_vmas", 5.0)
    add("vector 1024x4x4 within 3x of bare numpy floor", vec4 and vec4["agent_steps_per_s"],
        floor4 and floor4["agent_steps_per_s"] / 3, "vector_vs_floor", 1 / 3)
    vec10 = _find(res["vector"], B=1024, N=10, M=10)
    add("vector 1024x10x10 >= 5x VMAS navigation 10 agents", vec10 and vec10["agent_steps_per_s"], 5 * nav10,
        "vector10_vs_vmas10", 5.0)
    sc = [r for r in res["scaling"] if 32 <= r["B"] <= 8192]
    if len(sc) >= 2:
        rates = [r["agent_steps_per_s"] for r in sc]
        add(f"per-world throughput within 2x from B={sc[0]['B']} to B={sc[-1]['B']} (min/max rate)", min(rates) / max(rates), 0.5)
        for key in sorted((k for k in paired if k.startswith("b32_vs_b")), key=lambda k: (len(k), k)):
            add(f"  paired: B=32 vs B={key[8:]}", None, None, key, 0.5)
    ref = _find(res.get("reference_policy", []), B=1024, N=4, M=4)
    big = res.get("parallel_big")
    speed = machine_speed(res)
    for goal, measured, target in (("reference policy act_batch 1024x4 >= 1 M robot-steps/s",
                                    ref and ref["robot_steps_per_s"], 1e6),
                                   (f"{big['N']} robots in one world >= 1000 env-steps/s", big["env_steps_per_s"], 1000.0)):
        add(goal, measured, target)
        if speed:  # the issue set these on its machine: the same goals at this machine's speed
            add(f"  same, target scaled x {speed:.3f} to this machine (machine_speed)",
                measured, target * speed)
    return out


def format_goals(rows):
    lines = ["", f"{'goal':70s} {'measured':>12s} {'target':>12s} {'ratio':>7s}  met  (p: paired rounds)"]
    for g in rows:
        m = "-" if g["measured"] is None else f"{g['measured']:12.4g}"
        t = "-" if g["target"] is None else f"{g['target']:12.4g}"
        r = "-" if g["ratio"] is None else f"{g['ratio']:7.2f}"
        met = "yes" if g["met"] else "no" if g["met"] is not None else "-"
        lines.append(f"{g['goal'][:70]:70s} {m:>12s} {t:>12s} {r:>7s}  {met:3s}  {'p' if g.get('paired') else ''}")
    return "\n".join(lines)


def plot(res, path, before=None):
    """Scaling PNG: agent-steps/s vs B (vector env), vs N and vs M (parallel env); `before`, an
    older results dict (benchmarks/results_before.json), is drawn dashed for comparison."""
    try:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except Exception as err:  # noqa: BLE001
        return f"matplotlib not importable ({err}); no plot written"
    fig, ax = plt.subplots(1, 3, figsize=(15, 4.5))
    sc = res["scaling"]
    ax[0].loglog([r["B"] for r in sc], [r["agent_steps_per_s"] for r in sc], "o-", label="vector env 4x4")
    ten = [r for r in res["vector"] if r["N"] == 10 and r["M"] == 10]
    if ten:
        ax[0].loglog([r["B"] for r in ten], [r["agent_steps_per_s"] for r in ten], "s-", label="vector env 10x10")
    for r in res["floor"]["vector"]:
        ax[0].axhline(r["agent_steps_per_s"], ls=":", color="gray")
    if before:
        old = before.get("scaling", [])
        ax[0].loglog([r["B"] for r in old], [r["agent_steps_per_s"] for r in old], "o--", color="C0", alpha=0.5,
                     label="4x4 before")
        old = [r for r in before.get("vector", []) if r["N"] == 10 and r["M"] == 10]
        ax[0].loglog([r["B"] for r in old], [r["agent_steps_per_s"] for r in old], "s--", color="C1", alpha=0.5,
                     label="10x10 before")
    ax[0].set(xlabel="worlds B", ylabel="agent-steps/s", title="vector env vs worlds (dotted: bare numpy floor)")
    ax[0].legend()
    for c, m in enumerate(sorted({r["M"] for r in res["parallel"]})):
        rows = [r for r in res["parallel"] if r["M"] == m]
        ax[1].plot([r["N"] for r in rows], [r["agent_steps_per_s"] for r in rows], "o-", color=f"C{c}", label=f"M={m}")
        old = [r for r in (before or {}).get("parallel", []) if r["M"] == m]
        if old:
            ax[1].plot([r["N"] for r in old], [r["agent_steps_per_s"] for r in old], "o--", color=f"C{c}", alpha=0.5,
                       label=f"M={m} before")
    ax[1].set(xlabel="robots N", ylabel="agent-steps/s", title="parallel_env, one world, vs robots")
    ax[1].legend()
    for n in sorted({r["N"] for r in res["parallel"]}):
        rows = [r for r in res["parallel"] if r["N"] == n]
        ax[2].plot([r["M"] for r in rows], [r["agent_steps_per_s"] for r in rows], "o-", label=f"N={n}")
    ax[2].set(xlabel="obstacles M", ylabel="agent-steps/s", title="parallel_env, one world, vs obstacles")
    ax[2].legend()
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)
    return None


def save(res, path):
    """Write the results as JSON (numpy scalars as plain numbers)."""
    def plain(x):
        if isinstance(x, dict):
            return {str(k): plain(v) for k, v in x.items()}
        if isinstance(x, (list, tuple)):
            return [plain(v) for v in x]
        if isinstance(x, (np.floating, np.integer, np.bool_)):
            return x.item()
        return x

    with open(path, "w") as f:
        json.dump(plain(res), f, indent=1)
