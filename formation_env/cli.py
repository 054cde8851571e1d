"""`formation-env` command line: run, evaluate, train, reproduce, scenarios, suites."""

from __future__ import annotations

import argparse
import os
import sys
from pathlib import Path

import numpy as np

import formation_env
from . import render  # its names load on first use
from .evaluation import evaluate, format_table, load_suite, suite_names
from .training.arguments import add_train_arguments


def _save_png(frame, path):
    """Write an (H, W, 3) uint8 frame to `path` atomically (a reader never sees half a file)."""
    os.environ.setdefault("PYGAME_HIDE_SUPPORT_PROMPT", "1")
    import pygame

    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(path.name + ".tmp.png")
    pygame.image.save(pygame.surfarray.make_surface(np.ascontiguousarray(frame.swapaxes(0, 1))), str(tmp))
    os.replace(tmp, path)


def run_episode(scenario, policy_name, seed, render_mode=None, max_cycles=None, frame_path=None, quiet=False):
    """Run one episode; returns a summary dict (final errors m, contact events, steps)."""
    from .policies import make_policy

    env = formation_env.parallel_env(scenario, render_mode=render_mode or ("rgb_array" if frame_path else None),
                                     max_cycles=max_cycles)
    policy = make_policy(policy_name, env)
    obs, infos = env.reset(seed=seed)
    policy.reset(seed=seed)
    contacts = {"robot": 0, "obstacle": 0, "wall": 0}
    joined, left, last, steps = [], [], dict(infos), 0
    while env.agents:
        before = set(env.agents)
        obs, _, term, _, infos = env.step(policy.act(obs))
        steps += 1
        if frame_path and steps % 10 == 0:
            env.render()  # feeds the renderer's trails
        last.update(infos)
        for info in infos.values():
            for k, events in info["collisions"].items():
                contacts[k] += events
        joined += [(a, infos[a]["t"]) for a in env.agents if a not in before]
        left += [(a, infos[a]["t"]) for a, done in term.items() if done]
    frame = env.render() if frame_path else None
    env.close()
    contacts["robot"] //= 2  # robot-robot events are seen by both robots of the pair
    summary = {"scenario": env.scenario.name, "policy": policy_name, "seed": seed, "steps": steps,
               "t_end": steps * env.dt, "final_error": {a: last[a]["distance_error"] for a in sorted(last)},
               "contacts": contacts, "joined": joined, "left": left}
    if frame_path is not None:
        _save_png(frame, frame_path)
        summary["frame"] = str(frame_path)
    if not quiet:
        print(f"{summary['scenario']}: policy {policy_name}, seed {seed}, {steps} steps ({summary['t_end']:.1f} s)")
        for verb, events in (("joined", joined), ("left", left)):
            for a, t in events:
                print(f"  {a} {verb} at t = {t:.2f} s")
        for a, e in summary["final_error"].items():
            print(f"  {a}: final distance to its node {100 * e:.2f} cm")
        c = summary["contacts"]
        print(f"  contact events: robot-robot {c['robot']}, robot-obstacle {c['obstacle']}, robot-wall {c['wall']}")
        if frame_path is not None:
            print(f"  last frame written to {frame_path}")
    return summary


def _parse_param(text):
    """NAME=VALUE with VALUE read as int, float or bool when it looks like one."""
    name, _, value = text.partition("=")
    for cast in (int, float):
        try:
            return name, cast(value)
        except ValueError:
            pass
    return name, {"True": True, "False": False, "true": True, "false": False}.get(value, value)


def _parser():
    parser = argparse.ArgumentParser(prog="formation-env", description=__doc__)
    sub = parser.add_subparsers(dest="command", required=True)
    run = sub.add_parser("run", help="run one episode and print what happened")
    run.add_argument("--scenario", default="paper_diamond", help="bundled name or TOML path")
    run.add_argument("--policy", default="reference", help="registered policy name")
    run.add_argument("--seed", type=int, default=0)
    run.add_argument("--max-cycles", type=int, default=None)
    run.add_argument("--render", choices=["human", "rgb_array"], default=None)
    run.add_argument("--frame", default=None, help="write the last frame as PNG here")
    run.add_argument("--record", default=None, help="write the episode as .mp4 or .gif (imageio)")
    rep = sub.add_parser("reproduce", help="the paper's two experiments: pass/fail table (and figures)")
    rep.add_argument("--seeds", type=int, default=20)
    rep.add_argument("--out", default=None, help="write criteria.json and the paper figures (PNG + CSV) here")
    rep.add_argument("--param", action="append", default=[], metavar="NAME=VALUE",
                     help="ReferenceParams override, e.g. paper_strict=True (repeatable)")
    sub.add_parser("scenarios", help="list bundled scenarios")
    sub.add_parser("suites", help="list evaluation suites and their scenarios")
    ev = sub.add_parser("evaluate", help="score policies on a suite and print the comparison table")
    ev.add_argument("--policy", action="append", required=True, help="registered policy name (repeat)")
    ev.add_argument("--suite", default="paper")
    ev.add_argument("--episodes", type=int, default=20, help="seeds per scenario")
    ev.add_argument("--seed", type=int, default=0, help="first seed")
    ev.add_argument("--out", default=None, help="directory for episodes.csv and summary.json")
    ev.add_argument("--workers", type=int, default=1)
    ev.add_argument("--backend", choices=["local", "ray"], default="local")
    ev.add_argument("--plots", action="store_true", help="write PNG plots under OUT/plots (matplotlib)")
    ev.add_argument("--no-progress", action="store_true")
    add_train_arguments(sub.add_parser("train", help="train an SB3 policy from a config file (needs the rl extra)"))
    return parser


def _train(args, parser):
    try:
        from formation_env.training.train import run_from_args
    except ImportError as err:
        parser.error(f"train needs the rl extra (pip install 'formation-env[rl]'): {err}")
    return run_from_args(args)


def _suites(args, parser):
    for name in suite_names():
        desc, entries = load_suite(name)
        print(f"{name}: {desc}")
        for e in entries:
            extra = ", ".join(f"{k}={v}" for k, v in e.overrides.items())
            print(f"    {e.label:16s} {e.scenario}{f' ({extra})' if extra else ''}")
    return 0


def _evaluate(args, parser):
    if args.plots and args.out is None:
        parser.error("--plots needs --out")
    _, summary = evaluate(args.policy, args.suite, args.episodes, args.seed, args.out, args.workers,
                          args.backend, progress=not args.no_progress, plots=args.plots)
    print(format_table(summary))
    if args.out:
        print(f"episodes: {Path(args.out) / 'episodes.csv'}  summary: {Path(args.out) / 'summary.json'}")
    return 0


def _scenarios(args, parser):
    for name in formation_env.scenario_names():
        print(f"{name:16s} {formation_env.get_scenario(name).description}")
    return 0


def _run(args, parser):
    if args.render == "human":
        summary = render.run_viewer(args.scenario, args.policy, args.seed, args.max_cycles)
        print(f"viewer closed after {summary['steps']} steps (seeds {summary['seeds']})")
    elif args.record:
        info = render.record_episode(args.scenario, args.policy, args.seed, args.record, args.max_cycles)
        print(f"recorded {info['frames']} frames ({info['width']}x{info['height']}) to {info['path']}")
    else:
        run_episode(args.scenario, args.policy, args.seed, args.render, args.max_cycles, args.frame)
    return 0


def _reproduce(args, parser):
    from formation_env.evaluation.reproduce import check, format_check, write_check

    rows = check(args.seeds, **dict(_parse_param(p) for p in args.param))
    print(format_check(rows))
    if args.out:
        write_check(rows, args.out)
        for path in render.paper_figures(args.out, seed=0):
            print(f"  wrote {path}")
    return 0 if all(r["pass"] for r in rows) else 1


_COMMANDS = {"train": _train, "suites": _suites, "evaluate": _evaluate, "scenarios": _scenarios, "run": _run,
             "reproduce": _reproduce}


def main(argv=None):
    """Entry point of the `formation-env` command; returns its exit status."""
    parser = _parser()
    args = parser.parse_args(argv)
    return _COMMANDS[args.command](args, parser)


if __name__ == "__main__":
    sys.exit(main())
