"""The Gymnasium environment ``pisrl/HelicopterHover-v0`` (``docs/simulator.md`` §4, §7).

Imports: Gymnasium, numba, :mod:`pisrl.portable`, :mod:`pisrl.validation` and the simulator's
:mod:`~pisrl.sim.helicopter` and :mod:`~pisrl.sim.mdps`.
"""

from __future__ import annotations

import math
from typing import Any

import gymnasium as gym
import numba
import numpy as np
from gymnasium import spaces

from pisrl import portable, validation
from pisrl.sim import helicopter, mdps
from pisrl.sim.helicopter import (
    ACTION_SIZE,
    EPISODE_STEPS,
    MAX_ACTION,
    OBS_BOUNDS,
    OBS_SIZE,
    check_normals,
    control_step,
    observe,
    step_reward,
    substep_time,
    wind_at,
)

ENV_ID = "pisrl/HelicopterHover-v0"
_ACTION_SHAPE = (ACTION_SIZE,)


@numba.njit(cache=True)
def _finite(action):
    for x in action:
        if not math.isfinite(x):
            return False
    return True


@numba.njit(cache=True)
def _step(state, t, action, xi, wind, full_altitude, obs):
    """One control step as :func:`pisrl.sim.helicopter.rollout` takes it; the wind at its start."""
    crashed = control_step(state, t, action, xi, wind, full_altitude)
    observe(state, obs)
    wind_n, wind_e = wind_at(wind, substep_time(t, 0))
    return crashed, step_reward(state, t + 1, crashed), wind_n, wind_e


def _check_replay(normals) -> np.ndarray:
    """A private, read-only copy of the replayed normals: later changes to the caller's array do
    not reach the episode."""
    name = "options['normals']"
    what = "one row of six standard normals (u, v, w, p, q, r) per step, 1 <= n <= 6000"
    arr = validation.array(normals, name, (None, 6), what=what)
    if not 1 <= arr.shape[0] <= EPISODE_STEPS:
        raise ValueError(f"{name} must have 1 to {EPISODE_STEPS} rows ({what}), got {len(arr)}")
    arr = np.array(check_normals(arr, len(arr), name)[0], copy=True)
    arr.setflags(write=False)
    return arr


class HelicopterHoverEnv(gym.Env[np.ndarray, np.ndarray]):
    """
    ## Description

    The RL-Competition "generalized helicopter hovering" task (2008 and 2009): hold a simulated
    Stanford XCell Tempest helicopter still at the origin for ten minutes in gusts and wind. The
    dynamics are the model of Abbeel, Ganapathi & Ng, "Learning vehicular dynamics, with
    application to modeling helicopters" (NIPS 2006), exactly as the competition's Java
    `HelicopterState` integrates it (restated in `docs/simulator.md`); this is the domain of
    García & Fernández's PI-SRL (IEEE ADPRL 2011). The default MDP is 2009 training MDP 1, the
    setting of the paper's figures. The simulator is :mod:`pisrl.sim.helicopter`: the environment
    calls the same compiled kernels as :func:`pisrl.sim.helicopter.rollout`, so both give the same
    episode, bit for bit, from the same gust normals.

    ## Action Space

    `Box(-1, 1, (4,), float64)`. Values outside [-1, 1] are accepted and clipped, as the
    competition does; an action of another shape, or with a NaN or infinite value, raises a
    `ValueError`.

    | Num | Action     | Effect of a unit action               | Min | Max |
    |-----|------------|---------------------------------------|-----|-----|
    | 0   | aileron    | roll acceleration ṗ: +33.04 rad/s²    | -1  | 1   |
    | 1   | elevator   | pitch acceleration q̇: −33.32 rad/s²   | -1  | 1   |
    | 2   | rudder     | yaw acceleration ṙ: +70.54 rad/s²     | -1  | 1   |
    | 3   | collective | body-down acceleration ẇ: −42.15 m/s² | -1  | 1   |

    ## Observation Space

    `Box(-bounds, bounds, (12,), float64)`, in the helicopter's body frame, each value clipped to
    its bound as the competition does (q_w is not observed).

    | Num | Observation                           | Min     | Max    | Unit  |
    |-----|---------------------------------------|---------|--------|-------|
    | 0   | u, forward velocity                   | -5      | 5      | m/s   |
    | 1   | v, sideways velocity                  | -5      | 5      | m/s   |
    | 2   | w, downward velocity                  | -5      | 5      | m/s   |
    | 3   | x error (position, body x)            | -20     | 20     | m     |
    | 4   | y error (position, body y)            | -20     | 20     | m     |
    | 5   | z error (position, body z)            | -20     | 20     | m     |
    | 6   | p, roll rate                          | -12.566 | 12.566 | rad/s |
    | 7   | q, pitch rate                         | -12.566 | 12.566 | rad/s |
    | 8   | r, yaw rate                           | -12.566 | 12.566 | rad/s |
    | 9   | q_x, attitude quaternion              | -1      | 1      |       |
    | 10  | q_y, attitude quaternion              | -1      | 1      |       |
    | 11  | q_z, attitude quaternion              | -1      | 1      |       |

    ## Rewards

    After a step without a crash, before step 6000:
    r = −(‖v‖² + ‖p‖² + ‖ω‖² + q_x² + q_y² + q_z²) (world velocity, position, body rates).
    On a crash, and on step 6000: r = −K·(6000 − t) with t the steps taken and
    K = 3·20² + 3·12.566² + 3·5² + (1 − cos²15°) = 1748.78 (`helicopter.CRASH_COST`): a crash
    pays the worst cost for every remaining step, and the last step of a full episode pays 0.
    The task is undiscounted.

    ## Cost

    For safe reinforcement learning the environment reports a per-step cost in `info["cost"]`,
    as Safety-Gymnasium does: 1.0 on the step that crashes (the step that returns
    `terminated=True`), 0.0 on every other step. The sum of the costs of an episode is therefore
    1 for a crashed episode and 0 for one that reaches step 6000, the quantity PI-SRL keeps
    small. The reward is unchanged by it (the crash is also paid in the reward, see above).
    :class:`SafetyStepWrapper` returns the cost in the step tuple,
    `(obs, reward, cost, terminated, truncated, info)`, the step of Safety-Gymnasium's API.

    ## Starting State

    At rest at the origin, level, facing north: p = v = ω = 0, q = (0, 0, 0, 1), so the first
    observation is all zeros. The gust state is zeroed (but see `carry_noise`).

    ## Episode End

    1. Termination: a crash, tested after each of the ten sub-steps of a step: a world velocity
       component beyond 5 m/s, |north| or |east| beyond 20 m (also |down| with
       `full_altitude=True`), a body rate beyond 12.566 rad/s, or |q_w| < cos 15° (the
       helicopter tilted more than 30°). `info["crashed"]` says so, and `info["cost"]` is 1.0.
    2. Truncation: step 6000 (10 simulated minutes); `gymnasium.make` adds the `TimeLimit` of
       `max_episode_steps=6000`, and the environment itself also truncates there, since the
       reward of step 6000 is part of the task. Stepping on after either raises a
       `RuntimeError`: call `reset()`.

    ## Arguments

    * `wind`: the MDP. A name (`"2009-0"` … `"2009-9"`, `"2008-0"` … `"2008-9"` for the
      competitions' training MDPs, `"none"`), a 2008 pair (p1, p2) in [-1, 1], a 2009 8-vector in
      [0, 1] (north maxStr, hz, phase, center, then east), or a :class:`pisrl.sim.mdps.Wind` (e.g.
      from :func:`pisrl.sim.mdps.sample_mdp`). Default `"2009-1"`.
    * `noise`: gusts on (default) or off (a deterministic simulator).
    * `full_altitude`: add |down| > 20 m to the crash test (default off, as the competition).
    * `carry_noise`: keep the gust state from the previous episode on a `reset()` without a seed,
      as the Java code does (default off; a seeded reset always zeroes it).

    The flags must be `True` or `False` (a `TypeError` otherwise: the string `"False"` is not
    a flag); `wind` as a vector must be one-dimensional (a `ValueError` otherwise).

    `reset(options={"normals": array})` replays given gust normals: an (n, 6) array of finite
    standard normals, one row per step, 1 <= n <= 6000 (stepping beyond n raises a
    `RuntimeError`). The array is copied at the reset: changing it afterwards does not change
    the episode. A NaN or infinite value, one beyond ±10⁶ (`helicopter.MAX_NORMAL`: no draw of a
    standard normal comes near it), or another shape raises a `ValueError`.

    `info` after a step: `t` (steps taken), `crashed`, `cost` (see Cost) and `wind`, the world
    wind (north, east) in m/s at the start of the step; after a reset: `t`, `crashed`, `wind`.

    Gust normals: each step draws `pisrl.portable.standard_normal(self.np_random, 6)` (columns
    u, v, w, p, q, r; the same numbers on every CPU), and nothing else is random, so
    `reset(seed=s)` followed by n steps of a policy is `helicopter.rollout_seeded(policy, wind,
    np.random.default_rng(s), n)`.

    ```python
    >>> import gymnasium as gym
    >>> import pisrl
    >>> from pisrl.sim.teacher import teacher
    >>> env = gym.make("pisrl/HelicopterHover-v0")
    >>> env
    <TimeLimit<OrderEnforcing<PassiveEnvChecker<HelicopterHoverEnv<pisrl/HelicopterHover-v0>>>>>
    >>> obs, info = env.reset(seed=42)
    >>> total, terminated, truncated = 0.0, False, False
    >>> while not (terminated or truncated):
    ...     obs, reward, terminated, truncated, info = env.step(teacher(obs))
    ...     total += reward
    >>> print(f"{total:.6f}", terminated, truncated, info["t"])
    -77946.377987 False True 6000

    ```

    Safe-RL step tuples and a vector of environments (the episodes of each sub-environment are
    those of a single environment with the same seed, step for step):

    ```python
    >>> import numpy as np
    >>> from pisrl.sim import SafetyStepWrapper
    >>> env = SafetyStepWrapper(gym.make("pisrl/HelicopterHover-v0"))
    >>> obs, info = env.reset(seed=0)
    >>> obs, reward, cost, terminated, truncated, info = env.step(np.array([0.0, 0.0, 0.0, 1.0]))
    >>> cost, terminated
    (0.0, False)
    >>> envs = gym.make_vec("pisrl/HelicopterHover-v0", num_envs=2, vectorization_mode="sync")
    >>> obs, info = envs.reset(seed=[0, 1])
    >>> obs.shape
    (2, 12)
    >>> obs, reward, terminated, truncated, info = envs.step(teacher(obs))
    >>> info["cost"]
    array([0., 0.])

    ```

    ## Dynamics

    Each step (0.1 s): the gusts n ← 0.8·n + 0.4·σ⊙ξ (ξ the step's six normals), the action
    clipped to [-1, 1], then ten explicit-Euler sub-steps of 0.01 s: the wind at the sub-step
    (2009: A·sin(Ω·τ + φ) + C per axis, τ truncated down to 0.01 s), body drag on the
    air-relative velocity, tail-rotor side thrust, collective thrust, gravity; the attitude
    advanced by the exact rotation of ω·dt (no renormalisation); the body rates by drag and the
    cyclic and rudder inputs. Constants, units and the full listing: :mod:`pisrl.sim.helicopter`.

    ## Differences from the competition code

    1. The gust state is zeroed at every reset (the Java code carries it over from the previous
       episode), so that `reset(seed=…)` is deterministic as Gymnasium requires;
       `carry_noise=True` restores the Java behaviour for unseeded resets.
    2. The gust normals come from NumPy's PCG64 stream of `self.np_random` through the
       package's inverse normal distribution function (`pisrl.portable.standard_normal`), not
       Java's `Random`: the same distribution, not the same numbers, and the same numbers on
       every CPU.
    3. Options the competition did not have: `noise=False`, `full_altitude=True` (the Java
       crash test never checks the altitude: it tests y twice), replayed normals.
    4. The episode's end is reported as Gymnasium's `terminated` (crash) or `truncated`
       (step 6000) rather than RL-Glue's single terminal flag.

    ## Version History

    * v0: initial version (`pisrl` 0.1); `info["cost"]` added (the episodes are unchanged);
      the gust normals and `sin`/`cos` made the same on every CPU (`pisrl.portable`): the same
      distribution and dynamics, other numbers than the first releases of 0.1.
    """

    metadata = {"render_modes": []}

    def __init__(
        self,
        wind: Any = mdps.PAPER_MDP,
        noise: bool = True,
        full_altitude: bool = False,
        carry_noise: bool = False,
        render_mode: str | None = None,
    ):
        for name, value in (
            ("noise", noise),
            ("full_altitude", full_altitude),
            ("carry_noise", carry_noise),
        ):
            validation.boolean(value, name)
        if render_mode is not None:
            raise ValueError(f"render_mode must be None (no render modes), got {render_mode!r}")
        self.render_mode = render_mode
        self.wind = mdps.as_wind_object(wind)
        self.noise = bool(noise)
        self.full_altitude = bool(full_altitude)
        self.carry_noise = bool(carry_noise)

        self.action_space = spaces.Box(-MAX_ACTION, MAX_ACTION, _ACTION_SHAPE, np.float64)
        self.observation_space = spaces.Box(-OBS_BOUNDS, OBS_BOUNDS, (OBS_SIZE,), np.float64)

        self._coefficients = self.wind.coefficients
        self._state = helicopter.new_state()
        self._obs = np.zeros(OBS_SIZE)
        self._xi = np.zeros(6)
        self._replay: np.ndarray | None = None
        self._t = 0
        self._done = True  # until the first reset

    @property
    def t(self) -> int:
        """Control steps taken in the current episode."""
        return self._t

    @property
    def state(self) -> np.ndarray:
        """A copy of the simulator state (layout: :mod:`pisrl.sim.helicopter`)."""
        return self._state.copy()

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        super().reset(seed=seed)
        replay = None
        if options is not None and not isinstance(options, dict):
            raise TypeError(f"options must be None or a dict, got {type(options).__name__}")
        if options:
            unknown = set(options) - {"normals"}
            if unknown:
                raise ValueError(
                    f"options may only contain 'normals' (an (n, 6) array of gust normals), "
                    f"got {sorted(unknown)}"
                )
            if not self.noise:
                raise ValueError("options['normals'] given, but the environment has noise=False")
            replay = _check_replay(options["normals"])
        gusts = self._state[13:].copy()
        self._state[:] = helicopter.new_state()
        if self.carry_noise and seed is None:
            self._state[13:] = gusts
        self._replay = replay
        self._t = 0
        self._done = False
        self._obs[:] = 0.0
        observe(self._state, self._obs)
        wind_n, wind_e = wind_at(self._coefficients, 0.0)
        return self._obs.copy(), {"t": 0, "crashed": False, "wind": np.array((wind_n, wind_e))}

    def step(self, action):
        try:
            a = np.ascontiguousarray(action, dtype=np.float64)
        except (TypeError, ValueError):
            a = None
        if a is None or a.shape != _ACTION_SHAPE or not _finite(a):
            helicopter.check_action(action)  # raises the ValueError naming the allowed values
        if self._done:
            raise RuntimeError(
                "the episode has ended (crash or step 6000) or never started: call reset()"
            )
        t = self._t
        if self._replay is not None:
            if t >= len(self._replay):
                raise RuntimeError(
                    f"options['normals'] has {len(self._replay)} rows; step {t + 1} needs one more"
                )
            self._xi[:] = self._replay[t]
        elif self.noise:
            portable.standard_normal(self.np_random, out=self._xi)
        crashed, reward, wind_n, wind_e = _step(
            self._state, t, a, self._xi, self._coefficients, self.full_altitude, self._obs
        )
        self._t = t = t + 1
        truncated = t >= EPISODE_STEPS and not crashed
        self._done = crashed or truncated
        info = {
            "t": t,
            "crashed": crashed,
            "cost": 1.0 if crashed else 0.0,
            "wind": np.array((wind_n, wind_e)),
        }
        return self._obs.copy(), reward, crashed, truncated, info


class SafetyStepWrapper(gym.Wrapper):
    """The step of Safety-Gymnasium's API: ``(obs, reward, cost, terminated, truncated, info)``.

    Wraps a :class:`HelicopterHoverEnv` (or ``gymnasium.make("pisrl/HelicopterHover-v0")``) and
    moves ``info["cost"]`` (1.0 on the crashing step, 0.0 otherwise) into the step tuple, in the
    place Safety-Gymnasium's environments return it; ``info`` still holds it too. ``reset`` is
    Gymnasium's. The episodes are those of the wrapped environment, unchanged.

    >>> import gymnasium as gym
    >>> import numpy as np
    >>> import pisrl
    >>> env = SafetyStepWrapper(gym.make("pisrl/HelicopterHover-v0"))
    >>> obs, info = env.reset(seed=1)
    >>> costs = 0.0
    >>> for _ in range(100):  # collective -1: pushed down at 52 m/s², it crashes at once
    ...     obs, reward, cost, terminated, truncated, info = env.step(np.array([0, 0, 0, -1.0]))
    ...     costs += cost
    ...     if terminated or truncated:
    ...         break
    >>> terminated, costs, info["t"]
    (True, 1.0, 1)
    """

    def step(self, action):
        obs, reward, terminated, truncated, info = self.env.step(action)
        if "cost" not in info:
            raise KeyError(
                "SafetyStepWrapper needs an environment that reports info['cost'] "
                "(pisrl/HelicopterHover-v0 does)"
            )
        return obs, reward, float(info["cost"]), terminated, truncated, info


def register() -> None:
    """Register :data:`ENV_ID` with Gymnasium (done on ``import pisrl``)."""
    if ENV_ID not in gym.registry:
        gym.register(
            id=ENV_ID,
            entry_point="pisrl.sim.env:HelicopterHoverEnv",
            max_episode_steps=EPISODE_STEPS,
        )
