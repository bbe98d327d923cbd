"""fit by gymnasium id: the table, the domain it builds, and gym.agent on the default envs."""

import dataclasses

import numpy as np
import pytest

import torchdrcpi
from torchdrcpi import cli, domains
from torchdrcpi.domains import gym_ids
from torchdrcpi.policies import RandomGridPolicy

gym = pytest.importorskip("gymnasium")
tgym = pytest.importorskip("torchdrcpi.gym")

# tiny settings: these tests check what is built, not how well it learns
TINY = dict(
    attempts=1,
    n_rollouts=2,
    horizon=5,
    n_uniform=12,
    n_directed=6,
    max_iterations=1,
    evaluation_episodes=2,
    progress=False,
)


def test_the_table_holds_gymnasiums_own_limits_and_thresholds():
    assert gym_ids.ids() == [
        "MountainCar-v0",
        "Acrobot-v1",
        "CartPole-v1",
        "Pendulum-v1",
        "MountainCarContinuous-v0",
    ]
    for gym_id in gym_ids.ids():
        task = gym_ids.get(gym_id)
        spec = gym.spec(gym_id)
        assert task.max_episode_steps == spec.max_episode_steps
        # gymnasium gives Pendulum-v1 no threshold: the table holds the library's -160
        assert task.reward_threshold == (spec.reward_threshold or -160.0)
        assert task.domain in domains.available()
    assert gym_ids.get("mountain_car") is None and gym_ids.get(3) is None


@pytest.mark.parametrize(
    "gym_id",
    # the mountain car's default fit takes minutes on a 2-core machine: in the full suite
    [pytest.param("MountainCar-v0", marks=pytest.mark.slow), "Acrobot-v1", "CartPole-v1"],
)
def test_fit_by_id_builds_the_documented_domain_and_the_default_env_is_accepted(gym_id):
    task = gym_ids.get(gym_id)
    result = torchdrcpi.fit(gym_id, **TINY)
    assert result.domain.name == task.domain
    expected = dataclasses.replace(domains.make(task.domain).params, **dict(task.domain_params))
    assert result.domain.params == expected
    # the task's settings apply where the call gives none (TINY gives these)
    settings = task.defaults()
    for name, value in settings.items():
        if name not in TINY:
            assert getattr(result.config, name) == value, name
    # the default environment, unchanged
    act = tgym.agent(result.policy, gym.make(gym_id))
    env = gym.make(gym_id)
    obs, _ = env.reset(seed=0)
    assert act(obs) in range(env.action_space.n)


def test_acrobot_id_is_gymnasiums_acrobot():
    task = gym_ids.get("Acrobot-v1")
    params = dict(task.domain_params)
    assert params["dt"] == gym.make("Acrobot-v1").unwrapped.dt == 0.2
    assert params["variant"] == "book" and gym.make("Acrobot-v1").unwrapped.book_or_nips == "book"


@pytest.mark.slow  # 5-20 s
def test_callers_settings_replace_the_tasks_also_by_the_papers_letters():
    r = torchdrcpi.fit("CartPole-v1", **{**TINY, "n_rollouts": 3}, domain_params={"noise_std": 0})
    assert r.config.n_rollouts == 3 and r.domain.noise_std == 0.0
    tiny = {k: v for k, v in TINY.items() if k != "n_rollouts"}
    r = torchdrcpi.fit("CartPole-v1", K=4, **tiny)
    assert r.config.n_rollouts == 4
    r = torchdrcpi.fit("MountainCar-v0", evaluation_steps=150, **TINY)
    assert r.config.evaluation_steps == 150
    # shorter episodes than the task's success horizon: their own plain criterion
    assert r.config.success_steps is None
    r = torchdrcpi.fit("MountainCar-v0", evaluation_steps=400, **TINY)
    assert r.config.success_steps == 200
    # a numpy integer is a number of steps too (not a refusal of a setting never given)
    r = torchdrcpi.fit("MountainCar-v0", evaluation_steps=np.int64(150), **TINY)
    assert r.config.evaluation_steps == 150 and r.config.success_steps is None


def test_environments_changed_after_construction_are_refused():
    # CartPoleEnv derives total_mass and polemass_length in __init__: the same pole mass set
    # on the domain and, later, on the environment still leaves other dynamics
    heavy = RandomGridPolicy(domains.make("cartpole", masspole=0.5), seed=0)
    env = gym.make("CartPole-v1")
    env.unwrapped.masspole = 0.5
    with pytest.raises(ValueError, match=r"total_mass: environment 1.1, domain 1.5"):
        tgym.agent(heavy, env)
    env.unwrapped.total_mass, env.unwrapped.polemass_length = 1.5, 0.25
    tgym.agent(heavy, env)  # consistent now: accepted
    # a noisy acrobot is not the deterministic task
    acrobot = RandomGridPolicy(domains.make("acrobot", dt=0.2, variant="book"), seed=0)
    env = gym.make("Acrobot-v1")
    tgym.agent(acrobot, env)
    env.unwrapped.torque_noise_max = 0.5
    with pytest.raises(ValueError, match=r"torque_noise_max: environment 0.5, domain 0"):
        tgym.agent(acrobot, env)


def test_policies_of_other_domains_are_still_refused():
    paper_acrobot = RandomGridPolicy(domains.make("acrobot"), seed=0)
    with pytest.raises(ValueError, match=r"dt: environment 0.2, domain 0.05"):
        tgym.agent(paper_acrobot, gym.make("Acrobot-v1"))
    car = RandomGridPolicy(domains.make("mountain_car"), seed=0)
    with pytest.raises(ValueError, match="simulates 'mountain_car_continuous'"):
        tgym.agent(car, gym.make("MountainCarContinuous-v0"))
    pole = RandomGridPolicy(domains.make("cartpole"), seed=0)
    with pytest.raises(ValueError, match=r"tau: environment 0.05"):
        env = gym.make("CartPole-v1")
        env.unwrapped.tau = 0.05
        tgym.agent(pole, env)


def test_cartpole_v0_has_the_same_dynamics_and_its_own_time_limit():
    """CartPole-v0 differs from v1 only in its TimeLimit (200 steps): a policy is accepted
    and gym.evaluate ends its episodes at 200 steps."""
    domain = domains.make("cartpole")

    class Balance(RandomGridPolicy):
        """Push towards the pole's lean and its velocity: balances 500 steps from D."""

        def __init__(self):
            self.domain = domain

        def __call__(self, states):
            return (states[:, 2] + 0.3 * states[:, 3] + 0.01 * states[:, 1] > 0).long()

    ev = tgym.evaluate(Balance(), gym.make("CartPole-v0"), episodes=3)
    assert ev.episode_rewards == (200.0, 200.0, 200.0) and ev.success_rate == 1.0
    assert tgym.evaluate(Balance(), gym.make("CartPole-v1"), episodes=3).mean_reward == 500.0


def test_cli_fits_by_id(capsys, tmp_path):
    path = tmp_path / "acrobot.pt"
    argv = ["fit", "Acrobot-v1", "--quiet", "--save", str(path)]
    for name in ("attempts", "n_rollouts", "horizon", "n_uniform", "max_iterations"):
        argv += ["--set", f"{name}={TINY[name]}"]
    argv += ["--set", "evaluation_episodes=2"]
    assert cli.main(argv) == 0
    assert "on Acrobot-v1 (acrobot domain" in capsys.readouterr().out
    policy = torchdrcpi.load_policy(path)
    tgym.agent(policy, gym.make("Acrobot-v1"))  # the saved policy keeps its dt and variant


@pytest.mark.slow  # 5-20 s
def test_the_paper_s_recipe_is_refused_for_an_id_with_the_call_that_gives_it():
    with pytest.raises(ValueError, match=r"fit\('acrobot', recipe='paper', domain_params=\{'dt'"):
        torchdrcpi.fit("Acrobot-v1", recipe="paper")
    with pytest.raises(ValueError, match=r"fit\('mountain_car', recipe='paper'\)"):
        torchdrcpi.fit("MountainCar-v0", recipe="paper", progress=False)
    # the suggested call runs the paper's recipe on gymnasium's acrobot dynamics
    result = torchdrcpi.fit(
        "acrobot", recipe="paper", domain_params={"dt": 0.2, "variant": "book"}, **TINY
    )
    assert result.domain.params.dt == 0.2 and result.config.acceptance == "return"
    tgym.agent(result.policy, gym.make("Acrobot-v1"))


@pytest.mark.parametrize("gym_id", gym_ids.ids())
def test_params_lists_the_settings_a_fit_by_id_uses(gym_id, capsys):
    import dataclasses

    from torchdrcpi.api import resolve_config, with_task_settings

    task = gym_ids.get(gym_id)
    rows = {r["name"]: r["default"] for r in cli.config_parameters(gym_id)}
    assert rows.pop("recipe") == "library"  # a choice of defaults, not a Config field
    used = resolve_config(task.domain, "drcpi", "rbf", with_task_settings(task, {}))
    assert rows == dataclasses.asdict(used)
    assert cli.main(["params", gym_id]) == 0
    out = capsys.readouterr().out
    assert f"defaults for {gym_id} ({task.domain} domain" in out
    assert f"evaluation_steps: int, default {used.evaluation_steps}" in out
