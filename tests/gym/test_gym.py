"""uvms/ReachAndHold-v0: Gymnasium's checker, determinism, the pilot loop's safety, and a pilot that succeeds."""

from __future__ import annotations

import subprocess
import sys

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

gym = pytest.importorskip("gymnasium")

from gymnasium.utils.env_checker import check_env  # noqa: E402

import uvms.gym  # noqa: E402


@pytest.fixture(scope="module")
def env():
    e = gym.make(uvms.gym.ENV_ID)
    yield e
    e.close()


def test_the_environment_passes_gymnasiums_checker(env):
    check_env(env.unwrapped, skip_render_check=True)
    assert env.spec.max_episode_steps == 750  # 30 s at 5 x 8 ms


def test_the_same_seed_gives_the_same_episode(env):
    def episode(seed):
        obs, _ = env.reset(seed=seed)
        rng = np.random.default_rng(0)
        out = [obs]
        for _ in range(20):
            out.append(env.step(rng.uniform(-1, 1, 6).astype(np.float32))[0])
        return np.array(out)

    a, b, c = episode(4), episode(4), episode(5)
    np.testing.assert_array_equal(a, b)
    assert not np.array_equal(a[0], c[0])  # another seed, another target and current


def test_the_pilot_loops_safety_stays_on(env):
    sim = env.unwrapped.sim
    assert sim.config.watchdog.max_ee_error > 0 and sim.config.watchdog.max_joint_rate > 0
    assert sim.config.kinematic.reach_margin > 0  # the command governor
    env.reset(seed=1)
    # flat out along one axis: the governor limits it, the loop never exceeds its speed limit
    limited = False
    for _ in range(100):
        info = env.step(np.array([1, 0, 0, 0, 0, 0], dtype=np.float32))[4]
        limited |= bool(info["command_limit"])
        assert np.linalg.norm(sim.telemetry.command[0:3]) <= sim.config.kinematic.max_ee_speed + 1e-9
    assert limited


def test_a_proportional_pilot_reaches_and_holds_the_target(env):
    obs, info = env.reset(seed=2)
    sim = env.unwrapped.sim
    for _ in range(env.spec.max_episode_steps):
        # the error in F_0 into the vehicle frame the action is given in, as a fraction of the limits
        R_0b = Rotation.from_quat(sim.telemetry.xi[3:7], scalar_first=True).as_matrix()
        linear = R_0b.T @ obs[0:3] * 4.0 / sim.config.kinematic.max_ee_speed
        angular = R_0b.T @ obs[3:6] * 2.0 / sim.config.kinematic.max_ee_rate
        obs, reward, terminated, truncated, info = env.step(np.clip(np.concatenate([linear, angular]), -1, 1))
        if terminated or truncated:
            break
    assert terminated and info["success"], info
    assert info["position_error"] < 0.05 and reward > 0.0


def test_the_vector_env_flies_the_episodes_of_a_sync_vector_env_to_the_bit():
    # short episodes that end both ways (reached and held, or out of time) and start anew
    kwargs = dict(max_episode_steps=12, tolerance=(0.3, 0.6), hold_time=0.08, target_range=0.2)
    ours = gym.make_vec(uvms.gym.ENV_ID, num_envs=4, **kwargs)
    sync = gym.make_vec(uvms.gym.ENV_ID, num_envs=4, vectorization_mode="sync", **kwargs)
    assert isinstance(ours.unwrapped, uvms.gym.ReachAndHoldVectorEnv)
    assert ours.single_observation_space == sync.single_observation_space
    assert ours.action_space == sync.action_space

    def same(a, b, where):
        for x, y in zip(a[:-1], b[:-1], strict=True):
            assert np.array_equal(x, y), f"{where}: {x} != {y}"
        for key in ("t", "position_error", "orientation_error", "held_for", "success", "hold_reason", "_t"):
            assert np.array_equal(a[-1][key], b[-1][key]), f"{where}: info {key}"

    same(ours.reset(seed=7), sync.reset(seed=7), "reset")
    rng = np.random.default_rng(1)
    ended = {"terminated": 0, "truncated": 0}
    for i in range(40):
        actions = rng.uniform(-1, 1, (4, 6)).astype(np.float32)
        a, b = ours.step(actions), sync.step(actions)
        same(a, b, f"step {i}")
        ended["terminated"] += int(a[2].sum())
        ended["truncated"] += int(a[3].sum())
    assert ended["terminated"] and ended["truncated"], ended  # both kinds of end and their autoresets were flown
    same(ours.reset(seed=[3, None, 5, None]), sync.reset(seed=[3, None, 5, None]), "reset with some seeds")
    for i in range(5):
        actions = rng.uniform(-1, 1, (4, 6)).astype(np.float32)
        same(ours.step(actions), sync.step(actions), f"step {i} after the reset")
    mask = np.array([False, True, False, True])
    a, b = ours.reset(seed=11, options={"reset_mask": mask}), sync.reset(seed=11, options={"reset_mask": mask})
    assert np.array_equal(a[0], b[0]) and np.array_equal(a[1]["_t"], mask) and np.array_equal(a[1]["t"], b[1]["t"])
    for i in range(5):
        actions = rng.uniform(-1, 1, (4, 6)).astype(np.float32)
        same(ours.step(actions), sync.step(actions), f"step {i} after a masked reset")
    ours.close()
    sync.close()


def test_import_uvms_and_the_server_pull_no_optional_or_heavy_package():
    code = (
        "import sys, uvms, uvms.scenario.sweep, server.app, server.cli\n"
        "optional = {'gymnasium', 'ray', 'foxglove', 'matplotlib'} & set(sys.modules)\n"
        "assert not optional, optional"
    )
    subprocess.run([sys.executable, "-c", code], check=True)
