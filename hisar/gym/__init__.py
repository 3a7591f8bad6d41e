"""Gymnasium environments on HISAR's controller and plant; importing this package registers them.

    import gymnasium
    import hisar.gym  # registers hisar/CameraPositioning-v0

    env = gymnasium.make("hisar/CameraPositioning-v0", render_mode="rgb_array")

Needs the ``gym`` extra (``pip install 'hisar-teleop[gym]'``). See docs/gym.md.
"""

from __future__ import annotations

import gymnasium

from hisar.gym.camera_positioning import CameraPositioningEnv

ENV_ID = "hisar/CameraPositioning-v0"
MAX_EPISODE_STEPS = 300  # 3 s at the default 5 cycles (10 ms) a step

if ENV_ID not in gymnasium.registry:
    gymnasium.register(
        id=ENV_ID,
        entry_point="hisar.gym.camera_positioning:CameraPositioningEnv",
        max_episode_steps=MAX_EPISODE_STEPS,
    )

__all__ = ["ENV_ID", "MAX_EPISODE_STEPS", "CameraPositioningEnv"]
