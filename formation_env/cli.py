"""`formation-env` command line: run, evaluate, train, reproduce, scenarios, suites. A user's
error (a bad name, number or file) ends the command with one line on stderr and exit status 2."""

from __future__ import annotations

import argparse
import dataclasses
import importlib.util
import sys
from pathlib import Path

import formation_env
from . import render  # its names load on first use
from .evaluation import evaluate, format_table, load_suite, suite_names
from .evaluation.harness import check_policies, check_suite
from .policies import policy_names
from .policies.reference import ReferenceParams
from .training.arguments import COUNT, SEED, add_train_arguments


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
        render.write_png(frame, frame_path)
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
    """NAME=VALUE of a ReferenceParams field, VALUE read as int, float or bool when it looks like one."""
    name, sep, value = text.partition("=")
    fields = [f.name for f in dataclasses.fields(ReferenceParams)]
    if not sep or name not in fields:
        raise ValueError(f"--param must be NAME=VALUE with NAME a ReferenceParams field ({', '.join(fields)}), got {text!r}")
    for cast in (int, float):
        try:
            return name, cast(value)
        except ValueError:
            pass
    return name, {"True": True, "False": False, "true": True, "false": False}.get(value, value)


class _Parser(argparse.ArgumentParser):
    """argparse whose errors are one line, `formation-env CMD: error: ...` (the usage is in --help)."""

    def error(self, message):
        self.exit(2, f"{self.prog}: error: {' '.join(str(message).split())}\n")


class _Help(argparse.ArgumentDefaultsHelpFormatter):
    """--help with each option's default, where it has one."""

    def _get_help_string(self, action):
        return action.help if action.default is None or action.default is False else super()._get_help_string(action)


def _checked(parser, call, *args, **kwargs):
    """call(*args, **kwargs) on the user's input; the ValueError, OSError or ImportError it raises
    for a bad value becomes the command's one-line error."""
    try:
        return call(*args, **kwargs)
    except (ValueError, OSError, ImportError) as err:
        parser.error(str(err))


def _parser():
    parser = _Parser(prog="formation-env", description=__doc__)
    sub = parser.add_subparsers(dest="command", required=True)

    def command(name, handler, text):
        cmd = sub.add_parser(name, help=text, description=text, formatter_class=_Help)
        cmd.set_defaults(handler=handler, command_parser=cmd)
        return cmd

    scenarios = f"bundled name ({', '.join(formation_env.scenario_names())}) or a .toml path"
    policies = f"registered name ({', '.join(policy_names())}) or sb3:PATH of a model.zip"
    run = command("run", _run, "run one episode and print what happened")
    run.add_argument("--scenario", default="paper_diamond", help=scenarios)
    run.add_argument("--policy", default="reference", help=policies)
    run.add_argument("--seed", type=SEED, default=0, help="episode seed (>= 0)")
    run.add_argument("--max-cycles", type=COUNT, default=None, help="steps (default: the scenario's duration / dt)")
    run.add_argument("--render", choices=["human", "rgb_array"], default=None, help="human: a window (the viewer)")
    run.add_argument("--frame", default=None, help="write the last frame as PNG here")
    run.add_argument("--record", default=None, help="write the episode as .mp4 or .gif (the video extra)")
    rep = command("reproduce", _reproduce, "the paper's two experiments: pass/fail table (and figures)")
    rep.add_argument("--seeds", type=COUNT, default=20, help="seeds 0 .. SEEDS-1 of each experiment")
    rep.add_argument("--out", default=None, help="write criteria.json and the paper figures (PNG + CSV) here")
    rep.add_argument("--param", action="append", default=[], metavar="NAME=VALUE",
                     help="ReferenceParams override, e.g. switch_margin=0 (repeatable)")
    command("scenarios", _scenarios, "list bundled scenarios")
    command("suites", _suites, "list evaluation suites and their scenarios")
    ev = command("evaluate", _evaluate, "score policies on a suite and print the comparison table")
    ev.add_argument("--policy", action="append", required=True, help=f"{policies}; repeat to compare, each once")
    ev.add_argument("--suite", default="paper", help=f"bundled name ({', '.join(suite_names())}) or a .toml path")
    ev.add_argument("--episodes", type=COUNT, default=20, help="seeds per scenario (>= 1)")
    ev.add_argument("--seed", type=SEED, default=0, help="first seed (>= 0)")
    ev.add_argument("--out", default=None, help="directory for episodes.csv and summary.json (a run there resumes)")
    ev.add_argument("--fresh", action="store_true", help="ignore and overwrite the episodes recorded in OUT")
    ev.add_argument("--workers", type=COUNT, default=1, help="processes running episodes")
    ev.add_argument("--action-repeat", type=COUNT, default=1,
                    help="engine steps of dt each decision is held for (>= 1; metrics still sample every engine step)")
    ev.add_argument("--backend", choices=["local", "ray"], default="local", help="ray: the ray extra")
    ev.add_argument("--plots", action="store_true", help="write PNG plots under OUT/plots (the plots extra)")
    ev.add_argument("--no-progress", action="store_true", help="no progress bar (there is none when stderr is not a terminal)")
    add_train_arguments(command("train", _train, "train an SB3 policy from a config file (needs the rl extra)"))
    return parser


def _needs(parser, module, extra, what):
    if importlib.util.find_spec(module) is None:
        parser.error(f"{what} needs {module}: pip install 'formation-env[{extra}]'")


def _train(args, parser):
    try:
        from formation_env.training.train import load_config, run_from_args
    except ImportError as err:
        parser.error(f"train needs the rl extra (pip install 'formation-env[rl]'): {err}")
    _checked(parser, load_config, args.config)
    if args.resume and not (Path(args.out) / "model.zip").is_file():
        parser.error(f"--resume: no {Path(args.out) / 'model.zip'} to continue from")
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
    _checked(parser, check_policies, args.policy)
    _checked(parser, check_suite, args.suite)
    if args.plots and args.out is None:
        parser.error("--plots needs --out")
    if args.plots:
        _needs(parser, "matplotlib", "plots", "--plots")
    if args.backend == "ray":
        _needs(parser, "ray", "ray", "--backend ray")
    if args.fresh and args.out is None:
        parser.error("--fresh needs --out")
    _, summary = evaluate(args.policy, args.suite, args.episodes, args.seed, args.out, args.workers,
                          args.backend, progress=not args.no_progress, plots=args.plots, fresh=args.fresh,
                          action_repeat=args.action_repeat)
    print(format_table(summary))
    if args.out:
        print(f"episodes: {Path(args.out) / 'episodes.csv'}  summary: {Path(args.out) / 'summary.json'}")
    return 0


def _scenarios(args, parser):
    for name in formation_env.scenario_names():
        print(f"{name:16s} {formation_env.get_scenario(name).description}")
    return 0


def _run(args, parser):
    _checked(parser, formation_env.get_scenario, args.scenario)
    _checked(parser, check_policies, [args.policy])
    if args.render == "human" and (args.frame or args.record):
        parser.error("--frame and --record draw off screen: drop --render human")
    if args.frame is not None and Path(args.frame).suffix.lower() != ".png":
        parser.error(f"--frame must end in .png, got {args.frame!r}")
    if args.render == "human":
        summary = render.run_viewer(args.scenario, args.policy, args.seed, args.max_cycles)
        print(f"viewer closed after {summary['steps']} steps (seeds {summary['seeds']})")
    elif args.record:
        _checked(parser, render.VideoFile, args.record)
        info = render.record_episode(args.scenario, args.policy, args.seed, args.record, args.max_cycles,
                                     frame_path=args.frame)
        print(f"recorded {info['frames']} frames ({info['width']}x{info['height']}) to {info['path']}")
        if info["frame"]:
            print(f"last frame written to {info['frame']}")
    else:
        run_episode(args.scenario, args.policy, args.seed, args.render, args.max_cycles, args.frame)
    return 0


def _reproduce(args, parser):
    from formation_env.evaluation.reproduce import check, format_check, write_check

    params = dict(_checked(parser, _parse_param, p) for p in args.param)
    _checked(parser, ReferenceParams, **params)
    rows = check(args.seeds, progress=True, **params)
    print(format_check(rows))
    if args.out:
        write_check(rows, args.out)
        for path in render.paper_figures(args.out, seed=0):
            print(f"  wrote {path}")
    return 0 if all(r["pass"] for r in rows) else 1


def main(argv=None):
    """Entry point of the `formation-env` command; returns its exit status."""
    args = _parser().parse_args(argv)
    return args.handler(args, args.command_parser)


if __name__ == "__main__":
    sys.exit(main())
