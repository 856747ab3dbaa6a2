"""Where a trained policy falls short of the per-target CEM oracle, target by target (issue 12, part 2).

  python bench/oracle_gap.py RUN_DIR [--step N] [--agent 0] [--oracle results/h100_oracle/oracle.npz]
                             [--sims policy,oracle,reference] [--every 11] --out results/oracle_gap

Jumps the policy's and the oracle's actions on the 726-target grid in each robot named by
``--sims``: ``policy`` is the run's own evaluation robot (``cfg.sim.accurate()``, its simulator
parameters), ``reference`` the ``SimConfig()`` defaults, ``oracle`` the previous defaults that
``results/h100_oracle`` was searched on (``ORACLE_ROBOT``; its actions replay there exactly). For each: both summaries (and the stored
oracle's, to see whether its actions still replay on this robot), per-target RPE side by side,
the gap binned by ring radius, height, front/back and action saturation (|a| > 0.95 in any of
the 5 numbers), and the reference reward (R_lt minus the weighted penalties) of both actions.

With ``--every K`` two local CEM searches run on every K-th grid target, in the first robot of
``--sims``, starting from the oracle's action: one that minimises the landing distance (the
oracle refined on this robot) and one that maximises the reward. If the reward's best jump near
the oracle's is less accurate than the refined oracle's, the reward itself caps the accuracy a
policy trained on it can reach.

``--actions-csv`` takes the policy's actions from a per-target evaluation CSV of eval.py (plain
or ``.gz``; the grid in its order) instead of a checkpoint: a run whose checkpoints were not kept
(the committed study runs) is analysed from its committed evaluation and its ``config.json``.

Writes ``gap.json`` (summaries, bins, reward check, local searches, per-target arrays) and
``gap.png``.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
if ROOT not in sys.path:
    sys.path.insert(0, ROOT)

SATURATED = 0.95
SIMS = ("policy", "reference", "oracle")
# the previous defaults (pyramidal cone, closed-form IK, platform top at the target): the robot
# results/h100_oracle was searched on (its actions replay there exactly)
ORACLE_ROBOT = dict(friction_cone="pyramidal", ik="closed_form", platform_anchor="top")


class _ActionsFromCsv:
    """The part of ``Policy`` this script uses, for a run with no checkpoint: the run's agent
    config and the actions that an evaluation CSV recorded for the grid."""

    def __init__(self, run_dir, path, agent):
        import csv
        import gzip

        import numpy as np

        from jumpjax.runs.run_dir import RunDir
        from jumpjax.grl import trainer
        from jumpjax.jump.planner import ACTION_NAMES

        run = RunDir(run_dir)
        self.cfg, self.step = run.cfg, None
        self.hparams = trainer.make_hparams(run.agent_config(agent))
        opener = gzip.open if path.endswith(".gz") else open
        with opener(path, "rt", newline="") as f:
            rows = list(csv.DictReader(f))
        columns = [f"action_{n}" for n in ACTION_NAMES]
        if not rows or any(c not in rows[0] for c in columns + ["target_x", "target_y", "target_z"]):
            raise ValueError(f"{path} is not a per-target evaluation CSV (needs target_x/y/z and {', '.join(columns)})")
        self.targets = np.array([[float(r[f"target_{a}"]) for a in "xyz"] for r in rows])
        self.actions = np.array([[float(r[c]) for c in columns] for r in rows])

    def act(self, targets):
        import numpy as np

        if targets.shape != self.targets.shape or not np.allclose(targets, self.targets):
            raise ValueError("the actions CSV does not hold the 726-target grid in its order")
        return self.actions


def _jumps(rollout, params, targets, actions):
    """Records of one batched rollout as numpy arrays (costs stacked as (N, 9))."""
    import jax
    import numpy as np

    records = jax.device_get(rollout(params, targets, actions).records)
    out = {k: np.asarray(v) for k, v in records._asdict().items() if k != "costs"}
    out["costs"] = np.stack([np.asarray(c) for c in records.costs], axis=-1)
    return out


def _bin_stats(mask, policy_rpe, oracle_rpe):
    import numpy as np

    n = int(mask.sum())
    if n == 0:
        return dict(n=0)
    p, o = policy_rpe[mask], oracle_rpe[mask]
    finite = np.isfinite(p) & np.isfinite(o)
    return dict(n=n, policy_mean_rpe=float(100 * np.mean(p[finite])), oracle_mean_rpe=float(100 * np.mean(o[finite])),
                gap_mean=float(100 * np.mean(p[finite] - o[finite])),
                policy_feasible=int(np.sum(p <= 0.1)), oracle_feasible=int(np.sum(o <= 0.1)))


def bins(targets, policy_rpe, oracle_rpe, policy_actions, c0):
    """The gap by ring radius, height, direction and saturation of the policy's action."""
    import numpy as np

    from jumpjax.task.targets import TEST_HEIGHTS, TEST_RADII, back_mask, front_mask

    radius = np.hypot(targets[:, 0], targets[:, 1])
    saturated = np.abs(policy_actions) > SATURATED
    out = dict(radius={}, height={}, direction={}, saturation={}, saturated_dim={})
    for r in TEST_RADII:
        out["radius"][f"{r:.3f}"] = _bin_stats(np.isclose(radius, r, atol=1e-6), policy_rpe, oracle_rpe)
    for z in TEST_HEIGHTS:
        out["height"][f"{z:.2f}"] = _bin_stats(np.isclose(targets[:, 2], z, atol=1e-6), policy_rpe, oracle_rpe)
    centre = radius < 1e-9
    for name, mask in (("front", front_mask(targets) & ~centre), ("back", back_mask(targets) & ~centre),
                       ("centre column", centre),
                       ("outside the front/back split", ~(front_mask(targets) | back_mask(targets)))):
        out["direction"][name] = _bin_stats(mask, policy_rpe, oracle_rpe)
    out["saturation"]["some |a| > 0.95"] = _bin_stats(saturated.any(1), policy_rpe, oracle_rpe)
    out["saturation"]["all |a| <= 0.95"] = _bin_stats(~saturated.any(1), policy_rpe, oracle_rpe)
    from jumpjax.jump.planner import ACTION_NAMES

    for i, name in enumerate(ACTION_NAMES):
        out["saturated_dim"][name] = dict(policy=int(saturated[:, i].sum()), **{
            "policy_at_-1": int(np.sum(policy_actions[:, i] < -SATURATED)),
            "policy_at_+1": int(np.sum(policy_actions[:, i] > SATURATED))})
    return out


def reward_check(policy_jumps, oracle_jumps, policy_rpe, oracle_rpe):
    """Does the reference reward rank the oracle's (more accurate) jump above the policy's?"""
    import numpy as np

    rp, ro = policy_jumps["reward"], oracle_jumps["reward"]
    more_accurate = oracle_rpe < policy_rpe
    penalty = lambda j: j["landing"] - j["reward"]  # what the penalties (and the max(0, .)) took off R_lt
    return dict(
        n_oracle_more_accurate=int(more_accurate.sum()),
        n_reward_agrees=int(np.sum(more_accurate & (ro > rp))),
        n_reward_prefers_less_accurate_policy_jump=int(np.sum(more_accurate & (rp >= ro))),
        n_oracle_reward_zero=int(np.sum(ro == 0)), n_policy_reward_zero=int(np.sum(rp == 0)),
        reward_mean=dict(policy=float(rp.mean()), oracle=float(ro.mean())),
        landing_mean=dict(policy=float(policy_jumps["landing"].mean()), oracle=float(oracle_jumps["landing"].mean())),
        penalty_median=dict(policy=float(np.median(penalty(policy_jumps))), oracle=float(np.median(penalty(oracle_jumps)))),
        spearman_reward_vs_rpe=dict(policy=_spearman(rp, -policy_rpe), oracle=_spearman(ro, -oracle_rpe)))


def _spearman(a, b):
    import numpy as np

    finite = np.isfinite(a) & np.isfinite(b)
    ra = np.argsort(np.argsort(a[finite])).astype(float)
    rb = np.argsort(np.argsort(b[finite])).astype(float)
    return float(np.corrcoef(ra, rb)[0, 1])


def local_cem(rollout, params, targets, start, key, c0, objective, iterations=4, population=16, std=0.15):
    """Per-target CEM around ``start`` (N, 5) that maximises ``objective`` ("reward": the reference
    reward; "accuracy": minus the landing distance); aborted or non-finite jumps rank last. The
    start action is candidate 0 of the first iteration, so the result is never worse than it.
    Returns the best action per target with its reward, RPE and landing distance."""
    import jax
    import numpy as np

    from jumpjax.evaluation import oracle
    from jumpjax.task.metrics import rpe

    if objective not in ("reward", "accuracy"):
        raise ValueError(f"objective must be 'reward' or 'accuracy', got {objective!r}")
    n = len(targets)
    repeated = np.repeat(targets, population, axis=0)
    mean, sd = np.asarray(start, float), np.full(start.shape, std)
    best = dict(score=np.full(n, -np.inf), reward=np.full(n, np.nan), rpe=np.full(n, np.nan),
                distance=np.full(n, np.nan), action=np.array(start, float))
    rows = np.arange(n)
    for i, k in enumerate(jax.random.split(key, iterations)):
        candidates = np.array(oracle._sample(k, mean, sd, population))
        if i == 0:
            candidates[:, 0] = start
        records = jax.device_get(rollout(params, repeated, candidates.reshape(n * population, 5)).records)
        bad = (np.asarray(records.aborted) | np.asarray(records.nonfinite)).reshape(n, population)
        reward = np.asarray(records.reward).reshape(n, population)
        distance = np.asarray(records.distance).reshape(n, population)
        score = np.where(bad | ~np.isfinite(distance), -np.inf, reward if objective == "reward" else -distance)
        winner = score.argmax(1)
        better = score[rows, winner] > best["score"]
        jump_rpe = np.asarray(rpe(np.asarray(records.c_end), repeated, c0)).reshape(n, population)
        for name, values in (("score", score), ("reward", reward), ("rpe", jump_rpe), ("distance", distance)):
            best[name] = np.where(better, values[rows, winner], best[name])
        best["action"][better] = candidates[rows, winner][better]
        new_mean, new_sd = oracle._refit(candidates, -score, max(1, population // 4), 0.02)
        mean, sd = np.asarray(new_mean), np.asarray(new_sd)
    best["episodes_per_target"] = iterations * population
    return best


def figure(path, targets, sims: dict, c0):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    first = next(iter(sims))
    s = sims[first]
    p, o = 100 * s["policy_rpe"], 100 * s["oracle_rpe"]
    fig, axes = plt.subplots(2, 2, figsize=(11, 9))
    ax = axes[0, 0]
    ax.scatter(np.clip(o, 0.1, 300), np.clip(p, 0.1, 300), s=6, alpha=0.6)
    ax.plot([0.1, 300], [0.1, 300], "k--", lw=0.8)
    ax.axhline(10, color="g", lw=0.6), ax.axvline(10, color="g", lw=0.6)
    ax.set(xscale="log", yscale="log", xlabel="oracle RPE %", ylabel="policy RPE %",
           title=f"per target ({first} robot)")
    ax = axes[0, 1]
    gap = p - o
    sc = ax.scatter(targets[:, 0] + 0.012 * (targets[:, 2] - 0.425) / 0.07, targets[:, 1], c=np.clip(gap, -20, 100),
                    s=10, cmap="viridis")
    fig.colorbar(sc, ax=ax, label="policy − oracle RPE (points)")
    ax.set(xlabel="x [m] (heights offset slightly)", ylabel="y [m]", title="gap on the grid (top view)", aspect="equal")
    ax = axes[1, 0]
    for key, label, offset in (("radius", "ring radius [m]", -0.2), ("height", "height [m]", 0.2)):
        b = s["bins"][key]
        xs = np.arange(len(b))
        ax.bar(xs + offset, [v.get("gap_mean", np.nan) for v in b.values()], width=0.4, label=label)
        for x, name in zip(xs, b):
            ax.annotate(name, (x + offset, 0), fontsize=6, rotation=90, ha="center", va="bottom")
    ax.set(xticks=[], ylabel="mean gap (points)", title="gap by ring radius and by height")
    ax.legend(fontsize=8)
    ax = axes[1, 1]
    rp, ro = s["policy_reward"], s["oracle_reward"]
    more = s["oracle_rpe"] < s["policy_rpe"]
    ax.scatter(rp[more], ro[more], s=6, label="oracle more accurate", alpha=0.6)
    ax.scatter(rp[~more], ro[~more], s=6, label="policy as accurate", alpha=0.6)
    top = max(rp.max(), ro.max()) * 1.05
    ax.plot([0, top], [0, top], "k--", lw=0.8)
    ax.set(xlabel="reward of the policy's jump", ylabel="reward of the oracle's jump", title="reference reward")
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("run_dir")
    parser.add_argument("--step", type=int, default=None, help="checkpoint (default: the latest)")
    parser.add_argument("--agent", type=int, default=0)
    parser.add_argument("--oracle", default=os.path.join(ROOT, "results", "h100_oracle", "oracle.npz"))
    parser.add_argument("--sims", default="policy", help="policy, reference, oracle, comma-separated (default policy)")
    parser.add_argument("--every", type=int, default=0, metavar="K",
                        help="local accuracy and reward searches from the oracle's action on every K-th target")
    parser.add_argument("--iterations", type=int, default=4, help="local search iterations (default 4)")
    parser.add_argument("--population", type=int, default=16, help="local search population (default 16)")
    parser.add_argument("--actions-csv", default=None, metavar="CSV",
                        help="the policy's grid actions from eval.py's per-target CSV (.csv or .csv.gz) instead of a checkpoint")
    parser.add_argument("--out", required=True, help="output directory (gap.json, gap.png)")
    args = parser.parse_args(argv)
    sims = [s.strip() for s in args.sims.split(",") if s.strip()]
    if not sims or any(s not in SIMS for s in sims) or args.every < 0:
        print(f"error: --sims must name some of {SIMS} (got {args.sims!r}) and --every be >= 0", file=sys.stderr)
        return 2
    import jax

    jax.config.update("jax_enable_x64", True)
    import numpy as np

    from jumpjax import SimConfig, SimParams, Simulator
    from jumpjax.evaluation.policy import Policy
    from jumpjax.runs.run_config import to_dict
    from jumpjax.task import metrics
    from jumpjax.task.targets import test_grid

    try:
        data = np.load(args.oracle)
        policy = (_ActionsFromCsv(args.run_dir, args.actions_csv, args.agent) if args.actions_csv
                  else Policy.load(args.run_dir, args.step, args.agent))
        targets = np.asarray(data["targets"], float)
        policy_actions = np.asarray(policy.act(targets), float)
    except (OSError, ValueError, FileNotFoundError) as err:
        print(f"error: {err}", file=sys.stderr)
        return 2
    if targets.shape != (726, 3) or not np.allclose(targets, test_grid()):
        print(f"error: {args.oracle} does not hold the 726-target grid in its order", file=sys.stderr)
        return 2
    oracle_actions = np.asarray(data["actions"], float)
    c0 = np.asarray(SimConfig().c0)
    robots = dict(reference=(SimConfig(), SimParams.default()),
                  policy=(policy.cfg.sim.accurate(), policy.hparams.sim),
                  oracle=(SimConfig(**ORACLE_ROBOT), SimParams.default()))
    report = dict(run_dir=args.run_dir, step=policy.step, agent=args.agent, oracle=args.oracle, actions_csv=args.actions_csv,
                  device=jax.devices()[0].device_kind, jax=jax.__version__, sims={},
                  policy_sim=to_dict(policy.cfg)["sim"])
    per_sim = {}
    for name in sims:
        sim_cfg, params = robots[name]
        rollout = jax.jit(Simulator(sim_cfg).rollout)
        t = time.perf_counter()
        both = _jumps(rollout, params, np.concatenate([targets, targets]), np.concatenate([policy_actions, oracle_actions]))
        seconds = time.perf_counter() - t
        pj = {k: v[:726] for k, v in both.items()}
        oj = {k: v[726:] for k, v in both.items()}
        prpe, orpe = metrics.rpe(pj["c_end"], targets, c0), metrics.rpe(oj["c_end"], targets, c0)
        entry = dict(seconds=seconds, policy=metrics.summarize(prpe, targets), oracle=metrics.summarize(orpe, targets),
                     bins=bins(targets, prpe, orpe, policy_actions, c0),
                     reward=reward_check(pj, oj, prpe, orpe),
                     oracle_saturated=int((np.abs(oracle_actions) > SATURATED).any(1).sum()),
                     policy_saturated=int((np.abs(policy_actions) > SATURATED).any(1).sum()))
        stored = np.asarray(data["rpe"], float)
        diff = np.abs(orpe - stored)
        entry["oracle_replay"] = dict(stored=metrics.summarize(stored, targets), median_abs_rpe_diff=float(np.median(diff)),
                                      n_within_1_point=int(np.sum(diff <= 0.01)))
        if np.median(diff) > 0.01:
            print(f"[{name}] warning: the stored oracle's actions do not replay on this robot (median |RPE difference| "
                  f"{100 * np.median(diff):.1f} points): it was searched on another model", flush=True)
        report["sims"][name] = entry
        per_sim[name] = dict(policy_rpe=prpe, oracle_rpe=orpe, bins=entry["bins"], policy_reward=pj["reward"],
                             oracle_reward=oj["reward"], policy_landing=pj["landing"], oracle_landing=oj["landing"])
        print(f"[{name}] {seconds:.0f} s: policy {entry['policy']['front_mean_rpe']:.1f} / {entry['policy']['back_mean_rpe']:.1f}"
              f" / {entry['policy']['n_feasible']}, oracle {entry['oracle']['front_mean_rpe']:.1f} / "
              f"{entry['oracle']['back_mean_rpe']:.1f} / {entry['oracle']['n_feasible']}", flush=True)
    if args.every > 0:
        name = sims[0]
        sim_cfg, params = robots[name]
        chosen = np.arange(0, len(targets), args.every)
        rollout = jax.jit(Simulator(sim_cfg).rollout)
        ref = per_sim[name]
        searches = {}
        for objective in ("accuracy", "reward"):
            t = time.perf_counter()
            found = local_cem(rollout, params, targets[chosen], oracle_actions[chosen], jax.random.key(1), c0, objective,
                              iterations=args.iterations, population=args.population)
            searches[objective] = dict(seconds=time.perf_counter() - t, **found)
        acc, rew = searches["accuracy"], searches["reward"]
        report["local_search"] = dict(
            robot=name, targets=chosen.tolist(), episodes_per_target=acc["episodes_per_target"],
            seconds={k: v["seconds"] for k, v in searches.items()},
            summary=dict(
                policy=metrics.summarize(ref["policy_rpe"][chosen], targets[chosen]),
                oracle_replayed=metrics.summarize(ref["oracle_rpe"][chosen], targets[chosen]),
                oracle_refined=metrics.summarize(acc["rpe"], targets[chosen]),
                reward_argmax=metrics.summarize(rew["rpe"], targets[chosen])),
            reward_mean=dict(policy=float(ref["policy_reward"][chosen].mean()),
                             oracle_replayed=float(ref["oracle_reward"][chosen].mean()),
                             oracle_refined=float(np.nanmean(acc["reward"])), reward_argmax=float(np.nanmean(rew["reward"]))),
            n_reward_argmax_less_accurate_than_refined=int(np.sum(rew["rpe"] > acc["rpe"] + 1e-9)),
            n_reward_argmax_infeasible=int(np.sum(rew["rpe"] > 0.1)), n_refined_infeasible=int(np.sum(acc["rpe"] > 0.1)),
            n_refined_reward_below_policy=int(np.sum(acc["reward"] < ref["policy_reward"][chosen])),
            per_target=dict(policy_rpe=ref["policy_rpe"][chosen].tolist(), refined_rpe=acc["rpe"].tolist(),
                            refined_reward=acc["reward"].tolist(), refined_action=acc["action"].tolist(),
                            reward_argmax_rpe=rew["rpe"].tolist(), reward_argmax_reward=rew["reward"].tolist(),
                            reward_argmax_action=rew["action"].tolist()))
        ls = report["local_search"]["summary"]
        print(f"[local search, {name}, {len(chosen)} targets] mean RPE: policy {ls['policy']['mean_rpe']:.1f}, "
              f"oracle replayed {ls['oracle_replayed']['mean_rpe']:.1f}, refined {ls['oracle_refined']['mean_rpe']:.1f}, "
              f"reward argmax {ls['reward_argmax']['mean_rpe']:.1f} %", flush=True)
    report["per_target"] = dict(target=targets.tolist(), policy_action=policy_actions.tolist(),
                                oracle_action=oracle_actions.tolist(),
                                **{f"{n}_{k}": v.tolist() for n, s in per_sim.items() for k, v in s.items() if k != "bins"})
    os.makedirs(args.out, exist_ok=True)
    from jumpjax.evaluation.evaluate import write_json

    write_json(report, os.path.join(args.out, "gap.json"))
    figure(os.path.join(args.out, "gap.png"), targets, per_sim, c0)
    print(f"wrote {args.out}/gap.json and gap.png")
    return 0


if __name__ == "__main__":
    sys.exit(main())
