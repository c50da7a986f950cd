# %% [markdown]
# # Step 2's learning runs (compute only; the figures and tables read the results)
#
# One unit per variant × replicate (`pisrl.experiments.step2.VARIANTS`), computed through
# `pisrl.experiments.pipeline` into `.pisrl-cache/` (resumable, cached by configuration, seed and
# code). Replicate r of every variant uses one seed, `pipeline.unit_seed(root, f"step2/seed-{r}")`,
# so all variants of a replicate start from the same step-1 case base (D17, built from the seed's
# "step1" child) and fly the same gusts (common random numbers, `pisrl.algorithm.fig6_improvement`'s
# spawn tree). The index is written as `.pisrl-cache/runs/<--index>-<root seed>.json`;
# `fig10_pisrl.py`, `fig11_actions.py` and `step2_table.py` read `step2`, `step2-seeds`,
# `step2-extra` and `step2-seeds-more` (one unit folder per name, shared between indexes). The
# measurement:
#
#     python replication/step2_runs.py --seeds 2 --jobs 2 --index step2
#     python replication/step2_runs.py --seeds 10 --jobs 2 --index step2-seeds \
#         --variants literal,variant,literal-nosafety,variant-nosafety
#     python replication/step2_runs.py --seeds 2 --jobs 2 --index step2-extra \
#         --variants scalar_sigma,per_episode-scalar_sigma
#     python replication/step2_runs.py --seeds 10 --jobs 2 --index step2-seeds-more \
#         --variants per_episode,no_rudder,discounted
#
# Run: `python replication/step2_runs.py --seeds 2 --jobs 2 [--variants literal,variant]`.

# %%
from __future__ import annotations

import argparse
import sys
from pathlib import Path

from pisrl.experiments import pipeline, step2

#: Configurations beyond `step2.VARIANTS`, for the rudder hypothesis (D10): one scalar
#: σ for all four actions (Eq. 2 with a single σ, the elevator's, the largest of D8's vector), so
#: the rudder gets ≈ 14× its own spread as noise.
EXTRA = {
    "scalar_sigma": {"sigma": 0.0171},
    "per_episode-scalar_sigma": {"sigma": 0.0171, "noise": "per_episode"},
}


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--seeds", type=int, default=2, help="replicates per variant")
    parser.add_argument("--first-seed", type=int, default=0)
    parser.add_argument("--jobs", type=int, default=1)
    parser.add_argument("--variants", default=",".join(step2.VARIANTS))
    parser.add_argument("--root-seed", type=int, default=pipeline.DEFAULT_ROOT_SEED)
    parser.add_argument("--budget-steps", type=int, default=6_000_000)
    parser.add_argument("--cache", type=Path, default=Path(".pisrl-cache"))
    parser.add_argument("--index", default="step2", help="index name (profile) to write")
    args = parser.parse_args([] if "ipykernel" in sys.modules else None)
    units = []
    names = args.variants.split(",")
    configs = {
        name: step2.ImprovementConfig(budget_steps=args.budget_steps).replace(
            **{**step2.VARIANTS, **EXTRA}[name]
        )
        for name in names
    }
    # replicates outer, variants inner: the first replicates of every variant finish first
    for r in range(args.first_seed, args.first_seed + args.seeds):
        for name in names:
            units.append(
                pipeline.Unit(
                    kind="step2",
                    name=f"step2/{name}/seed-{r}",
                    compute="pisrl.experiments.step2:compute",
                    config=configs[name].to_dict(),
                    seed=pipeline.unit_seed(args.root_seed, f"step2/seed-{r}"),
                    cost=float(args.budget_steps),
                )
            )
    plan = pipeline.Plan(units, args.cache)
    index = plan.write_index(args.index, args.root_seed, extra={"variants": names})
    print(f"{len(units)} units; index {index}", flush=True)

    def show(msg):
        if msg[0] == "start":
            print("start", msg[1], flush=True)

    report = pipeline.execute(plan, None, pipeline.LocalExecutor(args.jobs, on_message=show))
    print("computed", len(report.computed), "cached", len(report.cached), "failed", report.failed)
    print(f"wall {report.wall_time_s:.0f} s")


if __name__ == "__main__":  # worker processes import this file
    main()
