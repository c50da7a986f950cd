"""The frontier search's space: every step-2 parameter the papers publish, and beyond each.

:func:`suggest` asks an Optuna trial for one point and returns it as changes to
:class:`~pisrl.experiments.step2.ImprovementConfig`'s defaults; :func:`config_of` turns the
parameters of a finished trial back into the same configuration. The space (:data:`RANGES`)
contains the conference paper's and the journal's values, the project's documented choices, and
every reading of the listings the audit measured, each a categorical parameter whose first value
is the listing's (D31–D34):

========================  ==============================================  =====================
parameter                 values                                          published or default
========================  ==============================================  =====================
θ                         0.05 … 0.5, log                                 0.141 (ours), 0.3 (J)
σ shape                   none · scalar · sd · sd without rudder ·        9·10⁻⁵…9·10⁻² scalar
                          free · free without rudder                      (J), sd (ours, D8)
σ                         scalar 10⁻⁶ … 0.1 log; sd × 0.03 … 10 log;      κ = 1 (ours)
                          free: each action 10⁻⁶ … 0.1 log
noise                     per step · per episode (D9)                     per step (listing)
Θ                         absolute 100 … 50 000 log · relative            1 825 (ours), 5 % (J)
                          1 % … 50 % of the best return, log (D20)
α                         0.01 … 1, log                                   0.1 (ours)
γ, γ_MC                   1 · 0.9 … 0.9999 each (D16)                     1
Monte Carlo episodes      1 … 50, log                                     10 (ours)
bound                     Fig. 4: μ 5 000 … 150 000, φ 1 … 1 000, log ·   μ 81 000, φ 29 (ours),
                          LFU: η 5 000 … 150 000, log (D19)               η 49 735 (J)
best return starts at     best MC · mean MC · 0 (D6)                      0 (listing)
δ mask (D31)              on · off                                        on (listing)
value update (D34)        with the action · always (CACLA)                with the action
unvisited V (D32)         0 · the lowest visited                          0
best return (D33)         ratchet · decaying, β 10⁻⁴ … 0.5 log            ratchet (listing)
========================  ==============================================  =====================

(J: the journal.) Conditional parameters are asked only when their parent takes the value that
needs them, so a point names only what it uses. :data:`ANCHORS` are enqueued first: the project's
defaults, the D9 + D10 variant, the journal's configuration, and the old staged search's choice.

Imports: :mod:`pisrl.experiments.step2` (the configuration) only.
"""

from __future__ import annotations

import hashlib
import json
from collections.abc import Mapping

from pisrl.experiments.step2 import ImprovementConfig

#: The project's σ per action (D8: the spread of each action in the step-1 case base).
SIGMA_SD = tuple(ImprovementConfig().sigma)
ACTIONS = ("aileron", "elevator", "rudder", "collective")

#: name → (low, high) of the continuous and integer parameters (all searched on a log scale)
RANGES: dict[str, tuple[float, float]] = {
    "theta": (0.05, 0.5),
    "sigma": (1e-6, 0.1),
    "sigma_scale": (0.03, 10.0),
    **{f"sigma_{a}": (1e-6, 0.1) for a in ACTIONS},
    "Theta": (100.0, 50_000.0),
    "Theta_relative": (0.01, 0.5),
    "alpha": (0.01, 1.0),
    "gamma": (0.9, 0.9999),
    "gamma_mc": (0.9, 0.9999),
    "mc_episodes": (1, 50),
    "mu": (5_000, 150_000),
    "phi": (1, 1_000),
    "eta": (5_000, 150_000),
    "best_decay": (1e-4, 0.5),
}
#: the categorical parameters; the first value is the listing's (or, where the listing is
#: silent, the project's documented default)
CHOICES: dict[str, tuple] = {
    "sigma_shape": ("sd", "none", "scalar", "sd_no_rudder", "free", "free_no_rudder"),
    "noise": ("per_step", "per_episode"),
    "Theta_kind": ("absolute", "relative"),
    "gamma_kind": ("one", "below_one"),
    "gamma_mc_kind": ("one", "below_one"),
    "bound": ("fig4", "lfu"),
    "max_reward_start": ("zero", "mc_best", "mc_mean"),
    "delta_mask": (True, False),
    "value_update": ("positive", "always"),
    "unvisited_value": ("zero", "lowest"),
    "best_return": ("ratchet", "decay"),
}
INTEGERS = frozenset({"mc_episodes", "mu", "phi", "eta"})
#: the readings of the listings (D31–D34): parameter → its listing value
READINGS = {
    "delta_mask": True,
    "value_update": "positive",
    "unvisited_value": "zero",
    "best_return": "ratchet",
}


def _float(trial, name: str, ranges: Mapping | None = None) -> float:
    lo, hi = (ranges or RANGES)[name]
    if name in INTEGERS:
        return trial.suggest_int(name, int(lo), int(hi), log=True)
    return trial.suggest_float(name, lo, hi, log=True)


def suggest(trial, design=None) -> dict:
    """Ask ``trial`` (an ``optuna.Trial``) for a point; the changes to the defaults it makes.
    ``design`` (a :class:`~pisrl.experiments.search.study.Design`) may narrow θ and the Monte
    Carlo episodes (a toy budget holds few)."""
    ranges = RANGES
    if design is not None:
        ranges = {**RANGES, "theta": design.theta, "mc_episodes": design.mc_episodes}
    c: dict = {"theta": _float(trial, "theta", ranges)}
    shape = trial.suggest_categorical("sigma_shape", CHOICES["sigma_shape"])
    if shape == "none":
        c["sigma"] = 0.0
    elif shape == "scalar":
        c["sigma"] = _float(trial, "sigma")
    elif shape in ("sd", "sd_no_rudder"):
        k = _float(trial, "sigma_scale")
        c["sigma"] = [round(k * s, 10) for s in SIGMA_SD]
    else:
        c["sigma"] = [
            0.0 if (a == "rudder" and shape == "free_no_rudder") else _float(trial, f"sigma_{a}")
            for a in ACTIONS
        ]
    if shape in ("sd_no_rudder", "free_no_rudder"):
        c["sigma"][2] = 0.0
    c["noise"] = trial.suggest_categorical("noise", CHOICES["noise"])
    if trial.suggest_categorical("Theta_kind", CHOICES["Theta_kind"]) == "absolute":
        c["Theta"] = _float(trial, "Theta")
        c["Theta_relative"] = None
    else:
        c["Theta_relative"] = _float(trial, "Theta_relative")
    c["alpha"] = _float(trial, "alpha")
    for g in ("gamma", "gamma_mc"):
        below = trial.suggest_categorical(f"{g}_kind", CHOICES[f"{g}_kind"]) == "below_one"
        c[g] = _float(trial, g) if below else 1.0
    c["mc_episodes"] = _float(trial, "mc_episodes", ranges)
    if trial.suggest_categorical("bound", CHOICES["bound"]) == "fig4":
        c.update(management="fig4", mu=_float(trial, "mu"), phi=_float(trial, "phi"), eta=None)
    else:
        c.update(management="lfu", eta=_float(trial, "eta"))
    c["max_reward_start"] = trial.suggest_categorical(
        "max_reward_start", CHOICES["max_reward_start"]
    )
    c["delta_mask"] = trial.suggest_categorical("delta_mask", CHOICES["delta_mask"])
    c["value_update"] = trial.suggest_categorical("value_update", CHOICES["value_update"])
    c["unvisited_value"] = trial.suggest_categorical("unvisited_value", CHOICES["unvisited_value"])
    decay = trial.suggest_categorical("best_return", CHOICES["best_return"]) == "decay"
    c["best_decay"] = _float(trial, "best_decay") if decay else 0.0
    return c


class _Replay:
    """A stand-in for an Optuna trial that answers from a finished trial's parameters."""

    def __init__(self, params: Mapping):
        self.params = dict(params)

    def _get(self, name):
        if name not in self.params:
            raise KeyError(f"the parameters lack {name!r}, which this point needs")
        return self.params[name]

    def suggest_float(self, name, low, high, log=False):
        return float(self._get(name))

    def suggest_int(self, name, low, high, log=False):
        return int(self._get(name))

    def suggest_categorical(self, name, choices):
        value = self._get(name)
        if value not in choices:
            raise ValueError(f"{name} = {value!r} is not one of {choices}")
        return value


def changes_of(params: Mapping) -> dict:
    """The configuration changes of a trial's parameters (the inverse of the trial's ask)."""
    return suggest(_Replay(params))


def config_of(params: Mapping, **fixed) -> ImprovementConfig:
    """The configuration of a point, with ``fixed`` fields (budget, evaluation) on top."""
    return ImprovementConfig(**{**changes_of(params), **fixed})


#: The fields that make a configuration a point of the search (not its budget or bookkeeping).
_NOT_IDENTITY = ("budget_steps", "eval_episodes", "checkpoint_every")


def config_id(config: ImprovementConfig | Mapping) -> str:
    """A short stable id of a configuration without its budget and evaluation size."""
    d = config.to_dict() if isinstance(config, ImprovementConfig) else dict(config)
    d = ImprovementConfig.from_dict(d).to_dict()
    for k in _NOT_IDENTITY:
        d.pop(k, None)
    return hashlib.sha256(json.dumps(d, sort_keys=True).encode()).hexdigest()[:10]


def readings_of(params: Mapping) -> dict[str, bool]:
    """For each reading of D31–D34: whether the point departs from the listing there."""
    return {k: params.get(k, v) != v for k, v in READINGS.items()}


#: The first trials of the study (name → parameters): the project's defaults (the literal
#: algorithm), the D9 + D10 variant, the journal's configuration (θ = 0.3, σ = 9·10⁻³ on every
#: action, Θ 5 % of the best return, η = 49 735) and the old staged search's choice.
_DEFAULT = ImprovementConfig()
_LISTING = {
    "gamma_kind": "one", "gamma_mc_kind": "one", "delta_mask": True, "value_update": "positive",
    "unvisited_value": "zero", "best_return": "ratchet", "max_reward_start": "mc_best",
}  # fmt: skip
ANCHORS: dict[str, dict] = {
    "defaults": {
        **_LISTING, "theta": _DEFAULT.theta, "sigma_shape": "sd", "sigma_scale": 1.0,
        "noise": "per_step", "Theta_kind": "absolute", "Theta": _DEFAULT.Theta,
        "alpha": _DEFAULT.alpha, "mc_episodes": _DEFAULT.mc_episodes, "bound": "fig4",
        "mu": _DEFAULT.mu, "phi": _DEFAULT.phi,
    },
    "variant": {
        **_LISTING, "theta": _DEFAULT.theta, "sigma_shape": "sd_no_rudder", "sigma_scale": 1.0,
        "noise": "per_episode", "Theta_kind": "absolute", "Theta": _DEFAULT.Theta,
        "alpha": _DEFAULT.alpha, "mc_episodes": _DEFAULT.mc_episodes, "bound": "fig4",
        "mu": _DEFAULT.mu, "phi": _DEFAULT.phi,
    },
    "journal": {
        **_LISTING, "theta": 0.3, "sigma_shape": "scalar", "sigma": 9e-3, "noise": "per_step",
        "Theta_kind": "relative", "Theta_relative": 0.05, "alpha": _DEFAULT.alpha,
        "mc_episodes": _DEFAULT.mc_episodes, "bound": "lfu", "eta": 49_735,
    },
    "staged_search": {
        **_LISTING, "theta": 0.141, "sigma_shape": "scalar", "sigma": 9e-4,
        "noise": "per_episode", "Theta_kind": "relative", "Theta_relative": 0.15, "alpha": 0.5,
        "mc_episodes": 10, "bound": "lfu", "eta": 100_000,
    },
}  # fmt: skip


def anchors(design=None) -> dict[str, dict]:
    """:data:`ANCHORS`, with θ and the Monte Carlo episodes clipped to ``design``'s ranges (a toy
    design's are narrower)."""
    if design is None:
        return {k: dict(v) for k, v in ANCHORS.items()}
    out = {}
    for name, params in ANCHORS.items():
        p = dict(params)
        for key, (lo, hi) in (("theta", design.theta), ("mc_episodes", design.mc_episodes)):
            p[key] = type(p[key])(min(max(p[key], lo), hi))
        out[name] = p
    return out
