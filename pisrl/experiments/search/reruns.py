"""The paper profile's re-runs of the search's choices, on the reported seeds, and the ablation.

:func:`best_units` re-runs each chosen configuration (``replication/search/chosen.json``) on the
reported step-2 seeds at its budget (``pisrl_best/<budget>/best/seed-<r>``) and, at 6 000 000
steps, each of its ingredients back to the project's default — a reading of the listing back to
the listing's (D31–D34) — one at a time, on the profile's ablation seeds
(``pisrl_best/6M/default-<ingredient>/seed-<r>``).
:func:`best_entry` is one entry of ``pisrl_best.json``.

Imports: :mod:`pisrl.experiments.pipeline`, ``step2``; the search's record.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence

from pisrl.experiments.pipeline import Unit, unit_seed
from pisrl.experiments.search import record
from pisrl.experiments.search.study import CRASH_LIMIT
from pisrl.experiments.step2 import ImprovementConfig

#: The fields each ingredient sets (the ablation puts them back to the defaults together).
INGREDIENT_FIELDS: dict[str, tuple[str, ...]] = {
    "sigma": ("sigma",),
    "noise": ("noise",),
    "theta": ("theta",),
    "Theta": ("Theta", "Theta_relative"),
    "alpha": ("alpha",),
    "gamma": ("gamma", "gamma_mc"),
    "bound": ("management", "mu", "phi", "eta", "hard_cap"),
    "mc_episodes": ("mc_episodes",),
    "max_reward_start": ("max_reward_start",),
    "delta_mask": ("delta_mask",),
    "value_update": ("value_update",),
    "unvisited_value": ("unvisited_value",),
    "best_decay": ("best_decay",),
}


def budget_label(budget_steps: int) -> str:
    """``6000000`` → ``"6M"`` (the unit names' budget part)."""
    if budget_steps % 1_000_000 == 0:
        return f"{budget_steps // 1_000_000}M"
    return str(budget_steps)


def ablations(config: ImprovementConfig) -> dict[str, ImprovementConfig]:
    """``config`` with one ingredient at a time back to the project's default (the ingredients
    where it differs from the default only)."""
    default = ImprovementConfig()
    out = {}
    for ingredient, fields in INGREDIENT_FIELDS.items():
        if all(getattr(config, f) == getattr(default, f) for f in fields):
            continue
        changes = {f: getattr(default, f) for f in fields}
        if ingredient == "Theta" and config.Theta_relative is not None:
            changes["Theta"] = default.Theta
        out[f"default-{ingredient}"] = config.replace(**changes)
    return out


def best_units(
    root_seed: int,
    *,
    seeds: int,
    overrides: Mapping,
    ablation_seeds: int | None = None,
    chosen: Sequence[Mapping] | None = None,
    budget_scale: float = 1.0,
    ablate_budgets: Sequence[int] = (6_000_000,),
) -> list[Unit]:
    """Units of the paper profile: each chosen configuration on ``seeds`` fresh seeds at its
    budget, and, at ``ablate_budgets``, each ingredient of it back to the default on the first
    ``ablation_seeds`` of them (default: all; the paper profile's ablations have 5).

    ``overrides``: the profile's step-2 overrides (evaluation size; its budget is replaced by the
    chosen one times ``budget_scale``, so that a toy profile runs toy budgets). The seeds are the
    reported step-2 runs' (``step2/seed-<r>``, common random numbers with them), never a search
    seed. Each unit runs its own step 1 (D17), like ``step2.run(config, seed)``.
    """
    chosen = record.read_chosen() if chosen is None else chosen
    units = []
    for c in chosen:
        budget = int(c["budget_steps"])
        label = budget_label(budget)
        config = ImprovementConfig.from_dict(c["config"])
        variants = {"best": config}
        if budget in ablate_budgets:
            variants.update(ablations(config))
        fixed = {k: v for k, v in overrides.items() if k != "budget_steps"}
        run_budget = max(int(round(budget * budget_scale)), 1)
        variants = {n: v.replace(**fixed, budget_steps=run_budget) for n, v in variants.items()}
        cost = record.unit_cost(run_budget, variants["best"].eval_episodes)
        for r in range(seeds):
            for name, cfg in variants.items():
                if name != "best" and ablation_seeds is not None and r >= ablation_seeds:
                    continue
                units.append(
                    Unit(
                        kind="step2",
                        name=f"pisrl_best/{label}/{name}/seed-{r}",
                        compute=record.COMPUTE,
                        config=cfg.to_dict(),
                        seed=unit_seed(root_seed, f"step2/seed-{r}"),
                        cost=cost,
                    )
                )
    return units


def best_entry(
    choice: Mapping, runs: Sequence[Mapping], config: ImprovementConfig | Mapping | None = None
) -> dict:
    """One entry of ``pisrl_best.json``: a chosen configuration (every field, loadable by
    :meth:`ImprovementConfig.from_dict`), the seeds of its re-runs and their means.

    ``runs``: one ``{"seed", "ratio", "crashes"}`` per re-run; ``config``: the re-runs'
    configuration (default: the search's choice at its budget).
    """
    if not runs:
        raise ValueError("best_entry: no re-run of the chosen configuration")
    if config is None:
        config = choice["config"]
    if not isinstance(config, ImprovementConfig):
        config = ImprovementConfig.from_dict(dict(config))
    pooled = record.pool(runs)
    return {
        "budget_steps": int(choice["budget_steps"]),
        "config": record.full_dict(config),
        "readings": choice.get("readings"),
        "seeds": [int(r["seed"]) for r in runs],
        "greedy_cost_ratio_mean": pooled["ratio"],
        "crashes_mean": pooled["crashes"],
        "greedy_cost_ratios": [float(r["ratio"]) for r in runs],
        "crashes": [int(r["crashes"]) for r in runs],
        "safe": pooled["crashes"] <= CRASH_LIMIT,
        "config_id": choice.get("config_id"),
        "search": {
            k: choice.get(k) for k in ("search_ratio_mean", "search_crashes_mean", "search_runs")
        },
    }
