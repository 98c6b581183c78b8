"""Gymnasium environments of the UVMS (``pip install 'uvms[gym]'``); importing this module registers them.

``import uvms`` never imports gymnasium: only ``import uvms.gym`` does::

    import gymnasium as gym
    import uvms.gym  # registers uvms/ReachAndHold-v0

    env = gym.make("uvms/ReachAndHold-v0")
    obs, info = env.reset(seed=1)
    envs = gym.make_vec("uvms/ReachAndHold-v0", num_envs=64)  # one SimulationBatch for all 64
"""

from __future__ import annotations

try:
    import gymnasium
except ImportError as exc:  # the library works without it; this module does not
    raise ImportError("uvms.gym needs gymnasium: pip install 'uvms[gym]'") from exc

from uvms.gym.reach import ReachAndHoldEnv, ReachAndHoldVectorEnv, ReachTask

ENV_ID = "uvms/ReachAndHold-v0"
if ENV_ID not in gymnasium.registry:
    gymnasium.register(
        id=ENV_ID, entry_point="uvms.gym.reach:ReachAndHoldEnv",
        vector_entry_point="uvms.gym.reach:ReachAndHoldVectorEnv", max_episode_steps=750,
    )  # fmt: skip

__all__ = ["ENV_ID", "ReachAndHoldEnv", "ReachAndHoldVectorEnv", "ReachTask"]
