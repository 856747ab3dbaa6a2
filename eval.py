"""Evaluate trained jumping policies as the paper does, beside the paper's numbers.

  python eval.py runs/quick-20261212-101500             # latest checkpoint, agent 0, 726-target grid, MJX
  python eval.py RUN --all --all-agents                 # every checkpoint: learning curve, feasibility maps
  python eval.py RUN --engine both --targets random:64:0  # MJX beside MuJoCo C on 64 training targets
  python eval.py RUN --oracle --oracle-budget 10:64     # the CEM ceiling of the action space and the gap
  python eval.py RUN --video 4                          # a video of the first 4 jumps
  python eval.py RUN --actor polyak --all-agents        # TD3's target actor (the online one's Polyak average)
  python eval.py RUN --perturb mass=1.1 --perturb friction=0.6,delay=2   # on robots unlike the model
  python eval.py RUN --robustness --all-agents --engine both --c-every 11  # the standard sweep, MuJoCo C on every 11th target
  python eval.py --baseline fddp --targets grid         # FDDP (ours, results/fddp_grid) beside the authors' FDDP and GRL
  python eval.py RUN --baseline fddp --fddp-solve       # ... with RUN's GRL evaluation, solving FDDP into --out (resumable)

Writes to RUN/eval (or --out): targets_ep<E>_agent<K>[_polyak]_<engine>.csv per evaluation, summary.json,
report.md, figures (PNG and PDF) and videos.
"""

from __future__ import annotations

import argparse
import dataclasses
import os
import sys


def parse_args(argv=None):
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("run_dir", metavar="RUN_DIR", nargs="?", default=None,
                        help="a training run (optional with --baseline fddp)")
    parser.add_argument("--baseline", choices=("fddp",), default=None,
                        help="fddp: report GRL, our FDDP and the authors' FDDP side by side")
    parser.add_argument("--fddp-results", default=None, metavar="DIR",
                        help="a bench/fddp.py results directory to read (default results/fddp_grid)")
    parser.add_argument("--fddp-solve", action="store_true",
                        help="run the FDDP solver into OUT/fddp instead (resumes; --workers processes)")
    which = parser.add_mutually_exclusive_group()
    which.add_argument("--step", type=int, default=None, help="checkpoint (training episodes); default the latest")
    which.add_argument("--all", action="store_true", help="every saved checkpoint, with the learning curve")
    agents = parser.add_mutually_exclusive_group()
    agents.add_argument("--agent", type=int, default=0, help="agent index in the run (default 0)")
    agents.add_argument("--all-agents", action="store_true")
    parser.add_argument("--targets", default="grid", help="grid (default), random:N:SEED, or a CSV file of x, y, z")
    parser.add_argument("--engine", choices=("mjx", "mujoco", "both"), default="mjx",
                        help="MJX (default), MuJoCo C, or both side by side")
    parser.add_argument("--oracle", action="store_true", help="also run the per-target CEM oracle")
    parser.add_argument("--oracle-budget", default="10:64", metavar="ITERS:POP",
                        help="CEM iterations and population per target (default 10:64)")
    parser.add_argument("--video", type=int, default=0, metavar="N", help="render the first N evaluated jumps")
    parser.add_argument("--gl-backend", default=None, help="egl, osmesa or glfw (default: automatic)")
    parser.add_argument("--actor", choices=("online", "polyak"), default="online",
                        help="which actor of each checkpoint: online (default, the one TD3 trains and explores "
                             "with) or polyak (TD3's target actor, its Polyak average)")
    parser.add_argument("--accurate", action="store_true",
                        help="evaluate with the accurate simulator (float64, Newton 4/4) whatever the run trained with")
    parser.add_argument("--sim", action="append", default=[], metavar="FIELD=VALUE",
                        help="evaluate with a changed SimConfig field, e.g. --sim ik=closed_form (repeatable)")
    parser.add_argument("--perturb", action="append", default=[], metavar="NAME=VALUE[,...]",
                        help="evaluate on a perturbed robot as well as the nominal one (repeatable; names in "
                             "jumpjax/jump/perturbation.py, e.g. mass=1.1, friction=0.6, kp=0.8, delay=2, tau_max=7)")
    parser.add_argument("--robustness", action="store_true",
                        help="the standard sweep: mass +-10/20 %%, mu 0.6/0.8, Kp/Kd +-20 %%, delay 2/5 ms, 7 Nm")
    parser.add_argument("--c-every", type=int, default=1, metavar="N",
                        help="with --perturb/--robustness, MuJoCo C jumps every N-th target only (MJX all)")
    parser.add_argument("--workers", type=int, default=1, help="processes for the MuJoCo C engine")
    parser.add_argument("--out", default=None, help="output directory (default RUN_DIR/eval)")
    parser.add_argument("--cache-dir", default=None,
                        help="persistent XLA compilation cache (default $JUMPJAX_CACHE_DIR or ~/.cache/jumpjax/xla; 'none': off)")
    parser.add_argument("--no-progress", action="store_true")
    args = parser.parse_args(argv)
    if args.run_dir is None and args.baseline is None:
        parser.error("RUN_DIR is required (unless --baseline fddp)")
    if args.baseline is None and (args.fddp_results or args.fddp_solve):
        parser.error("--fddp-results and --fddp-solve need --baseline fddp")
    if args.baseline and (args.all or args.all_agents or args.oracle or args.video):
        parser.error("--baseline fddp takes neither --all, --all-agents, --oracle nor --video")
    if args.baseline and args.actor != "online":
        parser.error("--actor picks a GRL checkpoint's actor: --baseline fddp takes none")
    if args.fddp_results and args.fddp_solve:
        parser.error("--fddp-results and --fddp-solve exclude each other")
    if (args.perturb or args.robustness) and (args.baseline or args.all or args.oracle or args.video):
        parser.error("--perturb and --robustness take neither --baseline, --all, --oracle nor --video")
    if args.c_every < 1:
        parser.error("--c-every needs N >= 1")
    return args


def run_robustness(args, run, steps, agents, targets, eval_cfg, out):
    """--perturb / --robustness: the policy on perturbed robots, per agent and engine, then the
    table (mean ± SD over agents) and figure."""
    from jumpjax.evaluation import robustness
    from jumpjax.evaluation.policy import Policy

    conds = robustness.conditions((robustness.STANDARD_SWEEP if args.robustness else ()) + tuple(args.perturb))
    engines = ("mjx", "mujoco") if args.engine == "both" else (args.engine,)
    policies = [Policy.load(run, steps[-1], agent, args.actor) for agent in agents]
    policies = [dataclasses.replace(p, cfg=dataclasses.replace(p.cfg, sim=eval_cfg.sim)) for p in policies]
    raw, tables = {}, {}
    for engine in engines:
        subset = targets if engine == "mjx" else targets[::args.c_every]
        runs = []
        for agent, policy in zip(agents, policies):
            result = robustness.evaluate_conditions(policy, subset, conds, engine, workers=args.workers)
            print(f"{engine}, agent {agent}: {len(conds)} conditions x {len(subset)} targets in {result['seconds']:.1f} s")
            runs.append(result)
        name = f"{engine} ({len(subset)} targets, {len(agents)} agent(s), {steps[-1]} episodes)"
        tables[name] = robustness.aggregate(runs)
        raw[name] = [dict(agent=a, seconds=r["seconds"], summary=r["summary"]) for a, r in zip(agents, runs)]
        print(robustness.markdown(tables[name], name))
    written = robustness.write(tables, raw, out)
    print("\n".join(["wrote:"] + [f"  {p}" for p in written]))
    return 0


def run_fddp_baseline(args):
    """--baseline fddp: GRL (RUN_DIR's evaluation, else the paper's), FDDP (ours) and FDDP (the
    authors') side by side in OUT/report.md, summary.json, comparison.csv and figures."""
    from jumpjax.evaluation import fddp_report

    out = args.out or (os.path.join(args.run_dir, "eval", "fddp") if args.run_dir else fddp_report.DEFAULT_OUT)
    try:
        if args.workers < 1:
            raise ValueError(f"--workers must be at least 1, got {args.workers}")
        results_dir = args.fddp_results or fddp_report.DEFAULT_RESULTS
        if args.fddp_solve:
            results_dir = fddp_report.solve_targets(args.targets, os.path.join(out, "fddp"), args.workers)
        fddp = fddp_report.load_results(results_dir, args.targets)
        try:
            authors = fddp_report.authors_method()
        except (FileNotFoundError, ValueError) as err:
            print(f"warning: the authors' per-target FDDP results: {err}; quoting §8", file=sys.stderr)
            authors = None
        if args.run_dir:
            import jax

            jax.config.update("jax_enable_x64", True)
            from jumpjax.jump.config import ACCURATE_SOLVER
            from jumpjax.runs import xla_cache

            xla_cache.enable(args.cache_dir)
            sim_changes = [f"sim.{item}" for item in args.sim]
            if args.accurate:
                sim_changes = [f"sim.{name}={value}" for name, value in ACCURATE_SOLVER.items()] + sim_changes
            engine = "mujoco" if args.engine == "mujoco" else "mjx"
            grl, _ = fddp_report.evaluate_grl(args.run_dir, fddp["ours"]["target"], fddp["ours"]["index"], args.step,
                                              args.agent, engine, sim_changes, args.workers)
        else:
            try:
                grl = fddp_report.paper_grl_method()
            except (FileNotFoundError, ValueError) as err:
                print(f"warning: the paper's GRL results: {err}", file=sys.stderr)
                grl = None
        comparison = fddp_report.build_comparison(fddp["ours"], authors, grl, fddp["ours_com"], fddp["info"])
    except (ValueError, FileNotFoundError) as err:
        print(f"error: {err}", file=sys.stderr)
        return 2
    written = fddp_report.write_report(comparison, out)
    print(fddp_report.format_markdown(comparison))
    print("\n".join(["wrote:"] + [f"  {p}" for p in written]))
    return 0


def _budget(text):
    try:
        iterations, population = (int(v) for v in text.split(":"))
    except ValueError:
        raise ValueError(f"--oracle-budget {text!r}: expected ITERS:POP, two integers") from None
    if iterations < 1 or population < 2:
        raise ValueError(f"--oracle-budget {text!r}: need ITERS >= 1 and POP >= 2")
    return iterations, population


def main(argv=None):
    args = parse_args(argv)
    from jumpjax.runs.xla_cache import quiet_native_noise

    quiet_native_noise()  # XLA:CPU's harmless cache-loader errors
    if args.baseline == "fddp":
        return run_fddp_baseline(args)
    import jax

    jax.config.update("jax_enable_x64", True)
    from tqdm.auto import tqdm
    from jumpjax.runs import xla_cache

    cache = xla_cache.enable(args.cache_dir)
    print(f"XLA compilation cache: {cache or 'off'}")
    from jumpjax.e2e.config import is_e2e_run

    if is_e2e_run(args.run_dir):  # the E2E baseline (issue 9): jumpjax/e2e/evaluate.py
        if args.actor != "online":
            print(f"error: --actor {args.actor} picks a GRL checkpoint's actor; {args.run_dir} is an E2E run",
                  file=sys.stderr)
            return 2
        from jumpjax.e2e.evaluate import evaluate_run

        return evaluate_run(args)

    from jumpjax.evaluation import evaluate, render
    from jumpjax.jump import model
    from jumpjax.jump.config import ACCURATE_SOLVER
    from jumpjax.evaluation.policy import Policy
    from jumpjax.runs.run_config import apply_overrides
    from jumpjax.runs.run_dir import RunDir
    from jumpjax.task.targets import load_targets

    try:
        if not os.path.isdir(args.run_dir):
            raise FileNotFoundError(f"run directory {args.run_dir} not found")
        run = RunDir(args.run_dir)  # reads only what evaluation needs: no training state, no simulator
        targets = load_targets(args.targets)
        saved = run.checkpoint_steps()
        if not saved:
            raise ValueError(f"{args.run_dir} has no checkpoint common to all agents")
        steps = saved if args.all else [saved[-1] if args.step is None else args.step]
        if steps[0] not in saved:
            raise ValueError(f"no checkpoint at step {steps[0]} in {args.run_dir}; saved: {saved}")
        agents = list(range(len(run.agents))) if args.all_agents else [args.agent]
        if not 0 <= agents[0] < len(run.agents):
            raise ValueError(f"--agent {args.agent}: {args.run_dir} has {len(run.agents)} agent(s)")
        budget = _budget(args.oracle_budget) if args.oracle else None
        sim_changes = [f"sim.{item}" for item in args.sim]
        if args.accurate:
            sim_changes = [f"sim.{name}={value}" for name, value in ACCURATE_SOLVER.items()] + sim_changes
        eval_cfg = apply_overrides(run.cfg, sim_changes)
        if args.video < 0:
            raise ValueError("--video N needs N >= 0")
    except (ValueError, FileNotFoundError) as err:
        print(f"error: {err}", file=sys.stderr)
        return 2

    out = args.out or os.path.join(args.run_dir, "eval")
    if args.perturb or args.robustness:
        try:
            return run_robustness(args, run, steps, agents, targets, eval_cfg, out)
        except ValueError as err:
            print(f"error: {err}", file=sys.stderr)
            return 2
    engines = evaluate.ENGINES if args.engine == "both" else (args.engine,)
    results = []
    bar = tqdm(total=len(steps) * len(agents) * len(engines), unit="eval", dynamic_ncols=True,
               disable=args.no_progress or len(steps) * len(agents) * len(engines) == 1)
    tag, which = ("", "") if args.actor == "online" else (f"_{args.actor}", f" ({args.actor} actor)")
    for step in steps:
        for agent in agents:
            policy = Policy.load(run, step, agent, args.actor)
            policy = dataclasses.replace(policy, cfg=dataclasses.replace(policy.cfg, sim=eval_cfg.sim))
            for engine in engines:
                result = evaluate.evaluate_policy(policy, targets, engine, workers=args.workers)
                evaluate.write_csv(result, os.path.join(out, f"targets_ep{step}_agent{agent:03d}{tag}_{engine}.csv"))
                results.append(result)
                s = result["summary"]
                bar.write(f"{step} episodes, agent {agent}{which}, {evaluate.ENGINE_NAMES[engine]}: "
                          f"front {s['front_mean_rpe']:.1f} %, back {s['back_mean_rpe']:.1f} %, "
                          f"RPE <= 10 %: {s['n_feasible']}/{len(targets)} ({result['seconds']:.1f} s)")
                bar.update()
    bar.close()
    oracle_result = None
    if budget:
        oracle_policy = dataclasses.replace(Policy.load(run, steps[-1], agents[0]),
                                            cfg=dataclasses.replace(run.cfg, sim=eval_cfg.sim))
        print(f"oracle: CEM {budget[0]} x {budget[1]} episodes per target on {len(targets)} targets")
        oracle_result = evaluate.run_oracle(oracle_policy, targets, *budget)
        s = oracle_result["summary"]
        print(f"oracle: front {s['front_mean_rpe']:.1f} %, back {s['back_mean_rpe']:.1f} %, "
              f"RPE <= 10 %: {s['n_feasible']}/{len(targets)} ({oracle_result['seconds']:.1f} s "
              f"after a compile of {oracle_result['compile_s']:.0f} s)")
    report = evaluate.build_report(args.run_dir, args.targets, results, oracle_result)
    written = [evaluate.write_json(report, os.path.join(out, "summary.json")),
               evaluate.write_markdown(report, os.path.join(out, "report.md"))]
    if args.all:
        written += evaluate.write_learning_curves(results, os.path.basename(os.path.normpath(args.run_dir)), out)
    written += evaluate.write_feasibility_maps(results, out)
    print("\n".join(["wrote:"] + [f"  {p}" for p in written]))
    if args.video:
        last = results[-1]
        jumps = list(zip(last["per_target"]["target"][:args.video], last["per_target"]["action"][:args.video]))
        try:
            path, _ = render.render_jumps(model.load(eval_cfg.sim), jumps,
                                          os.path.join(out, f"jumps_ep{last['step']}_agent{last['agent']:03d}.mp4"),
                                          params=policy.hparams.sim,
                                          backend=args.gl_backend)
        except (render.NoGLBackend, ValueError) as err:
            print(f"error: video: {err}", file=sys.stderr)
            return 1
        print(f"  {path} ({len(jumps)} jump(s) replayed in MuJoCo C, captioned with the replay's RPE)")
    return 0


if __name__ == "__main__":
    code = main()
    from jumpjax.runs.process_exit import exit_now  # after main (its start-up is timed), which imports jumpjax

    exit_now(code)  # without the interpreter's teardown (about 1 s after a GPU run)
