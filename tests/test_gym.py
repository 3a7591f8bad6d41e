"""The Gymnasium environment (hisar.gym): the checker, determinism, a policy that centres, parallel envs."""

from __future__ import annotations

import gymnasium  # (the test extra installs the gym extra's gymnasium: CI runs these)
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

from hisar.gym import ENV_ID, MAX_EPISODE_STEPS, CameraPositioningEnv


def centring_policy(observation: np.ndarray) -> np.ndarray:
    """Pan toward the tip: image x right is pan +x, image y (down) is pan -y."""
    x, y = observation[-2:]
    return np.clip(np.array([3 * x, -3 * y]), -1, 1).astype(np.float32)


def test_the_environment_passes_gymnasium_s_checker() -> None:
    env = gymnasium.make(ENV_ID)
    check_env(env.unwrapped)
    assert env.spec is not None and env.spec.max_episode_steps == MAX_EPISODE_STEPS
    env.close()


def test_a_seed_gives_the_same_episode() -> None:
    runs = []
    for _ in range(2):
        env = CameraPositioningEnv()
        observation, _ = env.reset(seed=7)
        trajectory = [observation]
        for _ in range(20):
            trajectory.append(env.step(np.array([0.5, -0.3], dtype=np.float32))[0])
        runs.append(np.array(trajectory))
    assert np.array_equal(runs[0], runs[1])
    other, _ = CameraPositioningEnv().reset(seed=8)
    assert not np.array_equal(other[-2:], runs[0][0][-2:])  # another seed, another target


def test_the_action_moves_the_view_and_centring_ends_the_episode() -> None:
    env = CameraPositioningEnv()
    observation, info = env.reset(seed=3)
    start = info["centring_error"]
    assert 0.3 <= start <= 0.8  # the target was placed inside the image as asked
    still, reward, *_ = env.step(np.zeros(2, dtype=np.float32))
    assert np.array_equal(still, observation) and reward == pytest.approx(-start, abs=1e-6)  # no action: nothing moves
    total, steps, terminated = 0.0, 0, False
    while not terminated and steps < MAX_EPISODE_STEPS:
        observation, reward, terminated, _, info = env.step(centring_policy(observation))
        total += reward
        steps += 1
        assert info["qp_failures"] == 0 and info["port_distance"] < 1e-9  # the fulcrum holds at every step
    assert terminated and info["centring_error"] < env.centred_within
    assert np.abs(observation[-2:]).max() < env.centred_within
    assert steps < MAX_EPISODE_STEPS


def test_effort_costs_reward() -> None:
    lazy, busy = CameraPositioningEnv(effort_weight=0.0), CameraPositioningEnv(effort_weight=1.0)
    for env in (lazy, busy):
        env.reset(seed=5)
    action = np.array([1.0, 1.0], dtype=np.float32)
    (_, r_lazy, *_), (_, r_busy, *_) = lazy.step(action), busy.step(action)
    assert r_lazy - r_busy == pytest.approx(2.0, abs=1e-9)  # the same motion, ‖a‖² = 2 more cost


def test_two_environments_run_in_parallel_under_async_vector_env() -> None:
    envs = gymnasium.vector.AsyncVectorEnv([lambda: gymnasium.make(ENV_ID) for _ in range(2)])
    try:
        observations, _ = envs.reset(seed=[11, 12])
        first = observations.copy()
        for _ in range(10):
            actions = np.stack([centring_policy(o) for o in observations])
            observations, *_ = envs.step(actions)
        assert observations.shape == (2, *CameraPositioningEnv().observation_space.shape)
        assert not np.array_equal(first, observations)  # both moved
    finally:
        envs.close()
    # each process ran the same episode as one environment here with its seed
    single = CameraPositioningEnv()
    observation, _ = single.reset(seed=11)
    assert np.array_equal(observation, first[0])


def test_render_gives_the_scope_s_picture(server_gl: None) -> None:
    env = CameraPositioningEnv(render_mode="rgb_array")
    env.reset(seed=2)
    picture = env.render()
    assert picture is not None and picture.shape == (240, 320, 3) and picture.dtype == np.uint8
    assert picture.std() > 5  # tissue, not a blank frame
    env.close()
    assert CameraPositioningEnv().render() is None  # no render mode: no picture, no renderer
