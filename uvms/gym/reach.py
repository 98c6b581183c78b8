"""``uvms/ReachAndHold-v0``: fly the end effector to a target pose in the current and hold it there.

The agent is the pilot: it commands the end-effector twist, exactly what the console's sticks
send (``Simulation.step(twist, frame="vehicle")``), and the pilot-grade loop does the rest, with
its safety on: the command governor, the velocity and joint limits, the watchdog and its hold.

Action, shape (6,), each in [-1, 1]: the end-effector twist in the vehicle frame, linear first,
as a fraction of the loop's limits (``max_ee_speed`` [m/s] for the linear part, ``max_ee_rate``
[rad/s] for the angular one). One action is held for ``frame_skip`` control periods (40 ms at
the reference 8 ms), a pilot's pace.

Observation, shape (24 + n,) for an arm of n joints ((30,) for the reference), float32, clipped
to the bounds of ``observation_space`` (:func:`observation_bounds`): what the pilot's HUD shows,
with the target in place of the pilot's eyes (the table for n = 6; past index 16 everything
moves by n - 6):

====== ===== ==================================================================================
index  unit  meaning
====== ===== ==================================================================================
0:3    m     target position minus the measured end effector's, in F_0
3:6    rad   orientation error, rotation vector of R_target R_e^T, in F_0
6:12   m/s,  the vehicle's body twist nu (linear, angular) in F_b
       rad/s
12:16  1     the vehicle's attitude Q_0b, scalar first
16     m     depth (-z of F_b)
17:23  rad   each joint's distance to its nearest limit
23     1     the commanded end effector is inside W_s (1) or not (0)
24     rad   psi_be, the angle between the end effector and the vehicle
25     1     the governor limited the last command (1) or not
26     1     the loop holds (e-stop or watchdog) (1) or flies (0)
27:30  m/s   the ocean current in F_0
====== ===== ==================================================================================

Reward per step: ``-(|p~| + 0.1 |theta~|) - 0.01 |a|^2`` [m, rad; action fraction], plus
``hold_bonus`` while the end effector is within ``tolerance`` of the target (position and
angle). Terminated once it has stayed there for ``hold_time`` [s] (``info["success"]``), or when
the plant diverges (``-divergence_penalty``); truncated by the time limit (``max_episode_steps``,
30 s of simulation by default).

``reset(seed=...)`` draws the target (a position offset from the initial end effector within
``target_range`` [m] per axis and a yaw offset within ``target_yaw_deg``) and the current (a
horizontal one, speed up to ``max_current`` [m/s], any direction) from the seeded generator, so
the same seed gives the same episode.

:class:`ReachAndHoldVectorEnv` is N of these in one :class:`~uvms.SimulationBatch`
(``gym.make_vec("uvms/ReachAndHold-v0", num_envs=N)``): the same episodes, to the bit, as
Gymnasium's ``SyncVectorEnv`` of N environments with the same seeds (next-step autoreset), at
the batch's throughput.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces
from gymnasium.utils.seeding import np_random
from gymnasium.vector import AutoresetMode, VectorEnv
from gymnasium.vector.utils import batch_space
from scipy.spatial.transform import Rotation

from uvms.errors import SimulationDiverged
from uvms.model import Model
from uvms.simulation import Simulation
from uvms.simulation_batch import SimulationBatch
from uvms.telemetry import Telemetry


def observation_bounds(n_joints: int) -> tuple[np.ndarray, np.ndarray]:
    """(low, high) of the observation for an arm of ``n_joints`` (see the module's table).

    Wide enough for any flight, tight enough to mean something.
    """
    high = np.array([50.0] * 3 + [np.pi] * 3 + [10.0] * 6 + [1.0] * 4 + [1e4] + [2 * np.pi] * n_joints
                    + [1.0, np.pi, 1.0, 1.0] + [5.0] * 3, dtype=np.float32)  # fmt: skip
    low = -high
    low[17 : 17 + n_joints] = -np.pi  # a joint margin is negative only past a limit
    low[[17 + n_joints, 19 + n_joints, 20 + n_joints]] = 0.0
    return low, high


@dataclass(frozen=True)
class ReachTask:
    """The task's settings: the keyword arguments of both environments.

    Attributes:
        frame_skip: control periods per action.
        target_range: half-width of the target's position offset per axis [m].
        target_yaw_deg: largest yaw offset of the target's attitude [deg].
        max_current: largest current speed drawn at reset [m/s].
        tolerance: (position [m], angle [rad]) within which the target counts as reached.
        hold_time: how long it must stay reached [s].
        hold_bonus: reward per step while reached.
        divergence_penalty: reward lost when the plant diverges.
    """

    frame_skip: int = 5
    target_range: float = 0.4
    target_yaw_deg: float = 20.0
    max_current: float = 0.4
    tolerance: tuple[float, float] = (0.05, 0.087)
    hold_time: float = 2.0
    hold_bonus: float = 1.0
    divergence_penalty: float = 100.0


class _Task:
    """The task's arithmetic for a loop's settings, shared by the environment and its vector form (one definition)."""

    def __init__(self, sim: Simulation, settings: ReachTask) -> None:
        self.settings = settings
        self.target_yaw = np.radians(settings.target_yaw_deg)
        self.dt = sim.config.dt
        kc = sim.config.kinematic
        self.scale = np.array([kc.max_ee_speed] * 3 + [kc.max_ee_rate] * 3)
        self.action_space = spaces.Box(-1.0, 1.0, shape=(6,), dtype=np.float32)
        self.obs_low, self.obs_high = observation_bounds(sim.model.n_joints)
        self.observation_space = spaces.Box(self.obs_low, self.obs_high, dtype=np.float32)

    def twist(self, action: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(the action clipped to [-1, 1], the twist it commands in the vehicle frame)."""
        a = np.clip(np.asarray(action, dtype=float), -1.0, 1.0)
        return a, a * self.scale

    def draw(self, rng: np.random.Generator, g_0e: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """An episode's draws, in this order: the current's heading and speed, the target's offset and yaw.

        Returns (the current v_c in F_0 (3,) [m/s], the target pose (4, 4) about the end effector g_0e).
        """
        heading = rng.uniform(-np.pi, np.pi)
        speed = rng.uniform(0.0, self.settings.max_current)
        current = np.array([speed * np.cos(heading), speed * np.sin(heading), 0.0])
        target = g_0e.copy()
        r = self.settings.target_range
        target[0:3, 3] += rng.uniform(-r, r, 3)
        yaw = Rotation.from_rotvec([0.0, 0.0, rng.uniform(-self.target_yaw, self.target_yaw)])
        target[0:3, 0:3] = yaw.as_matrix() @ g_0e[0:3, 0:3]
        return current, target

    @staticmethod
    def errors(targets: np.ndarray, g_0e: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Position [m] and orientation (rotation vector [rad]) of each target relative to its end effector, in F_0.

        Targets and end-effector poses (N, 4, 4) give (N, 3) each; row k's arithmetic is the same
        whatever N, so one environment and its vector form agree to the bit.
        """
        p_err = targets[:, 0:3, 3] - g_0e[:, 0:3, 3]
        # R_target R_e^T, each element's three products summed in order
        R = (targets[:, 0:3, None, 0:3] * g_0e[:, None, 0:3, 0:3]).sum(axis=-1)
        return p_err, Rotation.from_matrix(R).as_rotvec()

    def observe(self, p_err: np.ndarray, ang_err: np.ndarray, tel: Telemetry) -> np.ndarray:
        obs = np.concatenate([
            p_err, ang_err, tel.zeta[0:6], tel.xi[3:7], [-tel.xi[2]], tel.joint_limit_margin,
            [float(tel.inside_ws), tel.psi_be, float(bool(tel.command_limit)), float(bool(tel.hold_reason))],
            tel.current,
        ])  # fmt: skip
        return np.clip(obs, self.obs_low, self.obs_high).astype(np.float32)

    def outcome(self, p_err: np.ndarray, ang_err: np.ndarray, a: np.ndarray, held: float) -> tuple[float, bool, float]:
        """After a step flown with action a: (reward, success, how long the target has been held [s])."""
        s = self.settings
        reached = bool(np.linalg.norm(p_err) < s.tolerance[0] and np.linalg.norm(ang_err) < s.tolerance[1])
        held = held + s.frame_skip * self.dt if reached else 0.0
        reward = -(np.linalg.norm(p_err) + 0.1 * np.linalg.norm(ang_err)) - 0.01 * float(a @ a)
        reward += s.hold_bonus if reached else 0.0
        return float(reward), held >= s.hold_time - 1e-9, held

    @staticmethod
    def info(p_err: np.ndarray, ang_err: np.ndarray, tel: Telemetry, held: float, success: bool) -> dict[str, Any]:
        return {
            "t": tel.t,
            "position_error": float(np.linalg.norm(p_err)),
            "orientation_error": float(np.linalg.norm(ang_err)),
            "held_for": held,
            "success": success,
            "hold_reason": tel.hold_reason,
            "command_limit": tel.command_limit,
        }


class ReachAndHoldEnv(gym.Env[np.ndarray, np.ndarray]):
    """Reach a target end-effector pose in current and hold it (see the module's docstring).

    Args:
        model: the UVMS (default: the reference one).
        task: the task's settings, :class:`ReachTask`'s fields (``frame_skip``, ``tolerance``, ...).
    """

    metadata = {"render_modes": []}  # noqa: RUF012 (gymnasium's class attribute)

    def __init__(self, model: Model | None = None, **task: Any) -> None:
        self.sim = Simulation(model)
        self.task = _Task(self.sim, ReachTask(**task))
        self.action_space = self.task.action_space
        self.observation_space = self.task.observation_space
        self.target = np.eye(4)
        self._held = 0.0

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None) -> tuple[np.ndarray, dict]:
        """Back to rest at the initial configuration, with a new target and current drawn from the seed."""
        super().reset(seed=seed)
        self.sim.estop = False
        tel = self.sim.reset()
        self.sim.current, self.target = self.task.draw(self.np_random, tel.ee_pose)
        self._held = 0.0
        tel = self.sim.telemetry
        p_err, ang_err = self._errors(tel)
        return self.task.observe(p_err, ang_err, tel), self.task.info(p_err, ang_err, tel, self._held, False)

    def _errors(self, tel: Telemetry) -> tuple[np.ndarray, np.ndarray]:
        p_err, ang_err = self.task.errors(self.target[None], tel.ee_pose[None])
        return p_err[0], ang_err[0]

    def step(self, action: np.ndarray) -> tuple[np.ndarray, float, bool, bool, dict]:
        """Hold the twist ``action`` x limits for ``frame_skip`` periods; reward, reached, diverged."""
        task = self.task
        a, twist = task.twist(action)
        try:
            for _ in range(task.settings.frame_skip):
                tel = self.sim.step(twist, "vehicle")
        except SimulationDiverged:
            tel = self.sim.telemetry
            p_err, ang_err = self._errors(tel)
            info = {**task.info(p_err, ang_err, tel, self._held, False), "diverged": True}
            return task.observe(p_err, ang_err, tel), -task.settings.divergence_penalty, True, False, info
        p_err, ang_err = self._errors(tel)
        reward, success, self._held = task.outcome(p_err, ang_err, a, self._held)
        return (
            task.observe(p_err, ang_err, tel),
            reward,
            success,
            False,
            task.info(p_err, ang_err, tel, self._held, success),
        )


class ReachAndHoldVectorEnv(VectorEnv):
    """N :class:`ReachAndHoldEnv` episodes flown in one :class:`~uvms.SimulationBatch`.

    The same episodes, to the bit, as ``SyncVectorEnv`` of N ``gym.make("uvms/ReachAndHold-v0")``
    with the same seeds (sub-environment i seeded with seed + i) and Gymnasium's next-step
    autoreset: an episode that ended returns, at the next step, its reset's observation with
    reward 0 and its action unused. ``max_episode_steps`` truncates as ``TimeLimit`` does.

    Args:
        num_envs: N.
        max_episode_steps: steps before truncation (None: never).
        model: as :class:`ReachAndHoldEnv`, for every sub-environment.
        threads: as ``SimulationBatch``.
        task: as :class:`ReachAndHoldEnv`, for every sub-environment.
    """

    metadata = {"render_modes": [], "autoreset_mode": AutoresetMode.NEXT_STEP}  # noqa: RUF012 (gymnasium's)

    def __init__(
        self,
        num_envs: int,
        max_episode_steps: int | None = None,
        model: Model | None = None,
        threads: int | None = None,
        **task: Any,
    ) -> None:
        self.num_envs = num_envs
        self.max_episode_steps = max_episode_steps
        self.batch = SimulationBatch(num_envs, model, threads=threads)
        self.task = _Task(self.batch.simulation(0), ReachTask(**task))
        self.single_action_space = self.task.action_space
        self.single_observation_space = self.task.observation_space
        self.action_space = batch_space(self.single_action_space, num_envs)
        self.observation_space = batch_space(self.single_observation_space, num_envs)
        self.targets = np.tile(np.eye(4), (num_envs, 1, 1))
        self._rngs: list[np.random.Generator | None] = [None] * num_envs  # as each sub-environment's np_random
        self._held = np.zeros(num_envs)
        self._steps = np.zeros(num_envs, dtype=np.int64)
        self._autoreset = np.zeros(num_envs, dtype=bool)
        self._obs = np.zeros((num_envs, self.task.obs_low.shape[0]), dtype=np.float32)  # the last returned

    def reset(
        self, *, seed: int | list[int | None] | None = None, options: dict[str, Any] | None = None
    ) -> tuple[np.ndarray, dict[str, Any]]:
        """Every episode anew, or those of ``options["reset_mask"]`` (N,) bool, as ``SyncVectorEnv``.

        Seeds as there: an int i gives sub-environment k the seed i + k, a list one each; a
        sub-environment not reset keeps its episode and returns its last observation.
        """
        N = self.num_envs
        seeds = [seed + k for k in range(N)] if isinstance(seed, int) else seed or [None] * N
        if len(seeds) != N:
            raise ValueError(f"expected {N} seeds, got {len(seeds)}")
        rows = np.ones(N, dtype=bool)
        if options is not None and "reset_mask" in options:
            rows = options["reset_mask"]
            if not (isinstance(rows, np.ndarray) and rows.dtype == np.bool_ and rows.shape == (N,) and rows.any()):
                raise ValueError(
                    f"options['reset_mask'] must be a bool array of shape ({N},) with a True, got {rows!r}"
                )
        # a seed starts the generator anew; None keeps the one in use (a fresh one at first), as gym.Env.reset
        for k in np.flatnonzero(rows).tolist():
            if seeds[k] is not None or self._rngs[k] is None:
                self._rngs[k] = np_random(seeds[k])[0]
        obs = self._obs.copy()
        infos: dict[str, Any] = {}
        self._begin(rows)
        p_err, ang_err = self.task.errors(self.targets, self.batch.ee_pose)
        for k in np.flatnonzero(rows).tolist():
            obs[k], info = self._reset_obs(k, p_err[k], ang_err[k])
            infos = self._add_info(infos, info, k)
        self._autoreset[rows] = False
        self._obs = obs
        return obs.copy(), infos

    def _begin(self, rows: np.ndarray) -> None:
        """New episodes for the rows set: rest at the initial configuration, their draws, their current."""
        currents = self.batch.current
        for k in np.flatnonzero(rows).tolist():
            self.batch.estop[k] = False
            self.batch.reset(k)
            rng = self._rngs[k]
            assert rng is not None  # reset made them
            currents[k], self.targets[k] = self.task.draw(rng, self.batch.ee_pose[k])
        self.batch.current = currents
        self._held[rows] = 0.0
        self._steps[rows] = 0

    def _reset_obs(self, k: int, p_err: np.ndarray, ang_err: np.ndarray) -> tuple[np.ndarray, dict[str, Any]]:
        tel = self.batch.telemetry(k)
        return self.task.observe(p_err, ang_err, tel), self.task.info(p_err, ang_err, tel, 0.0, False)

    def step(self, actions: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, dict[str, Any]]:
        """Every episode one step (``frame_skip`` periods of its twist); the ended ones start anew."""
        N, task, batch = self.num_envs, self.task, self.batch
        a, twists = task.twist(np.reshape(actions, (N, 6)))
        for _ in range(task.settings.frame_skip):
            batch.step(twists, "vehicle")
        # the episodes that had ended start anew (their step's periods were flown and are dropped)
        restart = self._autoreset
        if restart.any():
            self._begin(restart)
        obs = np.empty((N, self.task.obs_low.shape[0]), dtype=np.float32)
        rewards, terminated = np.zeros(N), np.zeros(N, dtype=bool)
        infos: dict[str, Any] = {}
        diverged = [bool(d) for d in batch.diverged]
        self._steps[~restart] += 1
        p_err, ang_err = task.errors(self.targets, batch.ee_pose)
        for k in range(N):
            if restart[k]:
                obs[k], info = self._reset_obs(k, p_err[k], ang_err[k])
            else:
                tel = batch.telemetry(k)
                obs[k] = task.observe(p_err[k], ang_err[k], tel)
                if diverged[k]:  # in this step: a diverged episode ended, and restarts at the next
                    rewards[k], terminated[k] = -task.settings.divergence_penalty, True
                    info = {**task.info(p_err[k], ang_err[k], tel, self._held[k], False), "diverged": True}
                else:
                    rewards[k], success, self._held[k] = task.outcome(p_err[k], ang_err[k], a[k], self._held[k])
                    terminated[k] = success
                    info = task.info(p_err[k], ang_err[k], tel, self._held[k], success)
            infos = self._add_info(infos, info, k)
        truncated = np.zeros(N, dtype=bool)
        if self.max_episode_steps is not None:
            truncated = ~restart & (self._steps >= self.max_episode_steps)
        self._autoreset = terminated | truncated
        self._obs = obs
        return obs.copy(), rewards, terminated, truncated, infos
