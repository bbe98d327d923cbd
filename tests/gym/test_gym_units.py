"""A fit by gymnasium id speaks gymnasium's units: its episode reward (the undiscounted sum
of the environment's rewards, as SB3's ``evaluate_policy`` reports it), its id and
reward threshold; the paper's return is labelled "discounted"; the id survives save/load."""

from __future__ import annotations

import dataclasses
import math
import warnings

import numpy as np
import pytest
import torch

import torchdrcpi
from torchdrcpi._streams import Streams
from torchdrcpi.domains import gym_ids

gymnasium = pytest.importorskip("gymnasium")

TINY = dict(K=6, U=80, M=20, L=2, H=80, evaluation_episodes=8, max_iterations=2)


def _fit(gym_id: str, **extra):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return torchdrcpi.fit(gym_id, seed=3, progress=False, **{**TINY, **extra})


def _gymnasium_rewards(result) -> list[float]:
    """gymnasium's own environment, from the initial states of the result's final
    evaluation (its ``"final"`` stream), each episode summed as gymnasium's rewards come."""
    from torchdrcpi.gym import agent

    task = gym_ids.get(result.task_id)
    dom = result.domain
    starts = dom.sample_initial(
        result.config.evaluation_episodes, Streams(result.seed, dom.device).generator("final")
    )
    env = gymnasium.make(task.gym_id)
    act = agent(result.policy, env)
    rewards = []
    for s in starts.cpu().numpy():
        env.reset(seed=0)
        raw = env.unwrapped
        raw.state = s.copy()  # the episode's initial state, in place of the reset's
        obs = raw._get_ob() if task.domain == "acrobot" else np.array(s, dtype=np.float32)
        total, done = 0.0, False
        while not done:
            obs, r, terminated, truncated, _ = env.step(act(obs))
            total += float(r)
            done = terminated or truncated
        rewards.append(total)
    env.close()
    return rewards


@pytest.mark.parametrize(
    "gym_id",
    [
        "CartPole-v1",
        pytest.param("MountainCar-v0", marks=pytest.mark.slow),
        pytest.param("Acrobot-v1", marks=pytest.mark.slow),
    ],
)
def test_episode_reward_is_what_gymnasium_gives(gym_id):
    extra = {"evaluation_steps": 1000} if gym_id == "Acrobot-v1" else {}
    if gym_id == "MountainCar-v0":
        extra = {"best_of": 1, "restarts": 1}
    result = _fit(gym_id, **extra)
    assert result.task_id == gym_id
    assert len(result.episode_rewards) == result.config.evaluation_episodes
    expected = _gymnasium_rewards(result)
    assert list(result.episode_rewards) == pytest.approx(expected, abs=1e-9)
    mean, std = float(np.mean(expected)), float(np.std(expected))
    assert result.mean_reward == pytest.approx(mean) and result.std_reward == pytest.approx(std)
    threshold = gymnasium.spec(gym_id).reward_threshold
    text = result.summary()
    assert f"episode reward {mean:.1f} ± {std:.1f} over {len(expected)} episodes" in text
    assert f"{gym_id}, reward threshold {threshold:g}" in text
    assert text.startswith(f"DRCPI on {gym_id} (")
    assert "discounted return" in text and ", return " not in text


def test_cartpole_reward_is_the_noise_free_episode_length():
    """CartPole gives 1 per step, the failing one too: each episode's reward is its
    length in the noise-free final evaluation (up to gymnasium's 500 steps)."""
    result = _fit("CartPole-v1")
    quiet = result.evaluation_noise_free
    assert result.config.evaluation_steps == 500
    assert result.mean_reward == pytest.approx(quiet.mean_steps)
    assert all(1 <= r <= 500 and r == int(r) for r in result.episode_rewards)


def test_the_id_and_its_rewards_survive_save_and_load(tmp_path):
    result = _fit("CartPole-v1")
    path = tmp_path / "r.pt"
    result.save(path)
    back = torchdrcpi.load_result(path)
    assert back.task_id == "CartPole-v1"
    assert back.episode_rewards == result.episode_rewards
    assert back.summary().splitlines()[3] == result.summary().splitlines()[3]


def test_old_result_files_load_without_an_id(tmp_path):
    """A file written before the id was recorded (no "task" entry) loads with None."""
    import json

    from torchdrcpi import _result_file

    result = _fit("CartPole-v1")
    path = tmp_path / "r.pt"
    result.save(path)
    payload = torch.load(path, weights_only=True)
    meta = json.loads(payload["meta"])
    del meta["task"]
    payload["meta"] = json.dumps(meta, sort_keys=True)
    payload["checksum"] = _result_file._checksum(
        payload["meta"], payload["tensors"], payload["policies"]
    )
    torch.save(payload, path)
    back = torchdrcpi.load_result(path)
    assert back.task_id is None and back.episode_rewards == () and back.mean_reward is None
    assert "gymnasium" not in back.summary()


def test_a_built_in_domain_has_no_id():
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        result = torchdrcpi.fit("cartpole", seed=3, progress=False, **TINY)
    assert result.task_id is None and result.episode_rewards == ()
    assert result.summary().startswith("DRCPI on cartpole (rbf kernel, seed 3)")
    assert not math.isnan(result.evaluation.mean_return)


def test_progress_of_a_fit_by_id_gives_the_episode_reward(capsys):
    """CartPole's episode reward is its episode length: the iteration line's mean is the
    accepted candidate's noise-free mean steps (over its acceptance episodes)."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        result = torchdrcpi.fit("CartPole-v1", seed=3, progress=1, **TINY)
    err = capsys.readouterr().err
    accepted = [line for line in err.splitlines() if ": accepted attempt" in line]
    records = [r for r in result.history if r.accepted]
    assert len(accepted) == len(records) == result.iterations >= 1
    for line, r in zip(accepted, records, strict=True):
        steps = r.evaluation.noise_free.mean_steps
        assert f"episode reward {steps:.1f} on average, noise-free (CartPole-v1, " in line
        assert "reward threshold 475)" in line and "discounted return" in line


@pytest.mark.slow
def test_the_mean_from_an_evaluation_matches_the_episodes():
    """The cost-free mean of the progress lines equals the mean of the replayed episode
    rewards where both apply (the final noise-free evaluation, Acrobot's rewards)."""
    from torchdrcpi._gym_units import mean_reward

    result = _fit(
        "Acrobot-v1", evaluation_steps=500, restarts=0
    )  # one final evaluation is all it needs
    task = gym_ids.get("Acrobot-v1")
    quiet = result.evaluation_noise_free
    assert mean_reward(task, quiet, result.config, True) == pytest.approx(result.mean_reward)
    shorter = dataclasses.replace(result.config, evaluation_steps=400)
    assert mean_reward(task, quiet, shorter, True) is None
