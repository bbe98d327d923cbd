"""Errors that say what was wrong and what is allowed, and the command line in its own
words: unknown names with suggestions, every numeric setting's range, vector envs, install
hints, foreign result files, warnings, --recipe, --threads, params ID and table's plan."""

import dataclasses
import math
import warnings

import pytest
import torch

import torchdrcpi
from torchdrcpi import api, domains, presets
from torchdrcpi._install import install_hint
from torchdrcpi.cli import main
from torchdrcpi.config import RULES, Config
from torchdrcpi.domains import gym_ids

# --- unknown names ---------------------------------------------------------------------------


@pytest.mark.parametrize(
    "name, suggestion",
    [
        ("MountainCar-v1", "did you mean 'MountainCar-v0'"),
        ("cartpol", "did you mean 'cartpole'"),
        ("Pendulum", "did you mean 'pendulum'"),
        ("LunarLander-v3", None),
    ],
)
def test_an_unknown_domain_lists_the_gymnasium_ids_and_the_closest_name(name, suggestion):
    with pytest.raises(ValueError) as info:
        torchdrcpi.fit(name)
    text = str(info.value)
    assert text.startswith(f"unknown domain {name!r}")
    for allowed in (*domains.available(), *gym_ids.ids()):
        assert allowed in text
    assert (suggestion in text) if suggestion else "did you mean" not in text


def test_an_unknown_setting_suggests_the_closest_name():
    with pytest.raises(ValueError, match=r"unknown parameter 'k'; did you mean 'K'\?"):
        torchdrcpi.fit("pendulum", k=20)
    with pytest.raises(ValueError, match=r"did you mean 'n_rollouts'"):
        torchdrcpi.fit("pendulum", n_rollout=20)
    assert presets.did_you_mean("zzzz", ["K", "horizon"]) == ""


def test_cli_set_with_a_lowercase_letter_says_did_you_mean(capsys):
    assert main(["fit", "pendulum", "--set", "k=20"]) == 2
    err = capsys.readouterr().err
    assert "unknown parameter 'k'; did you mean 'K'?" in err and err.count("\n") == 1


# --- every numeric setting's range -----------------------------------------------------------

# field -> (a value outside its meaning, the allowed range as the message says it)
OUT_OF_RANGE = {
    "attempts": (0, "an integer >= 1"),
    "n_rollouts": (0, "an integer >= 1"),
    "horizon": (-3, "an integer >= 1"),
    "epsilon": (2.0, "in [0, 1]"),
    "dominance_z": (-1.0, ">= 0"),
    "C": (0.0, "> 0"),
    "kernel_gamma": (-1.0, "> 0"),
    "degree": (0, "an integer >= 1"),
    "coef0": (math.inf, "a finite number"),
    "n_uniform": (0, "an integer >= 1"),
    "n_directed": (0, "an integer >= 1"),
    "max_iterations": (0, "an integer >= 1"),
    "evaluation_episodes": (0, "an integer >= 1"),
    "evaluation_steps": (0, "an integer >= 1"),
    "svm_tol": (0.0, "> 0"),
    "initial_resolution": (0, "an integer >= 1"),
    "round_size": (0, "an integer >= 1"),
    "confidence_delta": (1.0, "in (0, 1)"),
    "tie_resolution": (1.5, "in [0, 1]"),
    "recovery_attempts": (-1, ">= 0"),
    "restarts": (-1, ">= 0"),
    "restart_below": (1.5, "in [0, 1]"),
    "noise_free_fraction": (1.0, "in [0, 1)"),
    "success_steps": (0, "an integer >= 1"),
    "visited_fraction": (-0.1, "in [0, 1]"),
    "first_action_steps": (0, "an integer >= 1"),
    "best_of": (0, "an integer >= 1"),
    "critic_steps": (0, "an integer >= 1"),
    "critic_starts": (0, "an integer >= 1"),
    "critic_horizon": (0, "an integer >= 1"),
    "critic_landmarks": (0, "an integer >= 1"),
    "critic_gamma": (0.0, "> 0"),
    "critic_ridge": (-1e-3, "> 0"),
}


def test_every_numeric_setting_has_a_range_here():
    numeric = {
        f.name
        for f in dataclasses.fields(Config)
        if any(t in str(f.type) for t in ("int", "float")) and "bool" not in str(f.type)
    }
    assert numeric == set(OUT_OF_RANGE) and numeric <= set(RULES)


@pytest.mark.parametrize("name", sorted(OUT_OF_RANGE))
def test_a_setting_outside_its_range_is_refused_before_any_work(name, monkeypatch):
    value, allowed = OUT_OF_RANGE[name]

    def no_run(*args, **kwargs):
        raise AssertionError("the fit started")

    monkeypatch.setattr(api, "_run", no_run)
    with pytest.raises(ValueError) as info:
        torchdrcpi.fit("pendulum", progress=False, **{name: value})
    text = str(info.value)
    assert text.startswith(f"{name} must be") and allowed in text


def test_epsilon_is_a_fraction_of_the_best_q():
    assert Config(epsilon=1.0).epsilon == 1.0 and Config(epsilon=0.0).epsilon == 0.0
    with pytest.raises(ValueError, match=r"epsilon must be a finite number in \[0, 1\], got 2"):
        Config(epsilon=2)


# --- gymnasium -------------------------------------------------------------------------------


def test_a_vector_env_is_refused_in_words():
    gym = pytest.importorskip("gymnasium")
    tgym = pytest.importorskip("torchdrcpi.gym")
    from torchdrcpi.policies import RandomGridPolicy

    policy = RandomGridPolicy(domains.make("mountain_car"), seed=0)
    envs = gym.make_vec("MountainCar-v0", num_envs=2)
    with pytest.raises(ValueError) as info:
        tgym.agent(policy, envs)
    text = str(info.value)
    assert "vector environments are not supported" in text
    assert "gymnasium.make('MountainCar-v0')" in text and "matches no torchdrcpi domain" not in text


def test_install_hints_work_from_a_checkout_and_from_a_release(monkeypatch):
    import os

    from torchdrcpi import _install

    root = _install._checkout()
    if root is not None:  # this test runs from the repository
        hint = install_hint("gym")
        assert f'-e "{root}[gym]"' in hint
        assert os.path.isfile(root / ".ci" / "constraints.txt")
        assert 'python -m pip install "torchdrcpi[gym]"' in hint  # the release's too
    monkeypatch.setattr(_install, "_checkout", lambda: None)
    assert install_hint("ray") == 'python -m pip install "torchdrcpi[ray]"'


# --- result files ----------------------------------------------------------------------------


def test_load_result_says_what_a_foreign_file_is(tmp_path):
    model = tmp_path / "model.pt"
    torch.save(torch.nn.Linear(2, 2), model)
    with pytest.raises(ValueError) as info:
        torchdrcpi.load_result(model)
    text = str(info.value)
    assert "is not a readable torchdrcpi result file" in text and "weights_only" not in text
    text_file = tmp_path / "notes.pt"
    text_file.write_text("hello")
    with pytest.raises(ValueError, match=r"torch\.load cannot read it"):
        torchdrcpi.load_result(text_file)
    plain = tmp_path / "plain.pt"
    torch.save({"a": torch.zeros(2)}, plain)
    with pytest.raises(ValueError, match=r"not a torchdrcpi result file \(it holds a dict\)"):
        torchdrcpi.load_result(plain)
    from torchdrcpi.policies import RandomGridPolicy

    policy_file = tmp_path / "policy.pt"
    RandomGridPolicy(domains.make("pendulum"), seed=0).save(policy_file)
    with pytest.raises(ValueError, match="it is a torchdrcpi policy file; read it with "):
        torchdrcpi.load_result(policy_file)


# --- the command line ------------------------------------------------------------------------


def test_cli_warnings_are_one_line_in_its_words(monkeypatch, capsys):
    from torchdrcpi.cli import params

    def warns(args):
        warnings.warn("\x1b[33mWARN: something\nto know\x1b[0m", UserWarning, stacklevel=1)
        return 0

    monkeypatch.setattr(params, "run_params", warns)
    before = warnings.showwarning
    with warnings.catch_warnings():
        warnings.simplefilter("always")
        assert main(["params"]) == 0
    err = capsys.readouterr().err
    assert err == "torchdrcpi: warning: WARN: something to know\n"
    assert warnings.showwarning is before


def test_threads_zero_is_refused_in_cli_words(capsys):
    with pytest.raises(SystemExit) as info:
        main(["fit", "pendulum", "--threads", "0"])
    assert info.value.code == 2
    err = capsys.readouterr().err
    assert "argument --threads: expected a whole number of threads from 1 to" in err
    assert "or None" not in err


def test_recipe_is_accepted_by_fit_params_and_table(monkeypatch, capsys, tmp_path):
    seen = {}

    def fake_fit(domain, config, **kwargs):  # the CLI fits through api.fit_resolved
        seen["config"] = config
        raise ValueError("stop here")

    monkeypatch.setattr(api, "fit_resolved", fake_fit)
    assert main(["fit", "mountain_car", "--recipe", "paper", "--quiet"]) == 2
    paper = presets.resolve_config("mountain_car", "drcpi", "rbf", {"recipe": "paper"})
    library = presets.resolve_config("mountain_car", "drcpi", "rbf", {})
    assert paper.acceptance != library.acceptance
    assert seen["config"].acceptance == paper.acceptance
    assert seen["config"].restarts == paper.restarts
    capsys.readouterr()
    assert main(["fit", "CartPole-v1", "--recipe", "paper"]) == 2  # the id departs from it
    assert "recipe='paper' does not apply to the gymnasium id" in capsys.readouterr().err
    assert main(["params", "mountain_car", "--recipe", "paper"]) == 0
    assert "paper recipe" in capsys.readouterr().out
    records = str(tmp_path / "runs.jsonl")
    argv = ["table", "--dry-run", "--domain", "pendulum", "--runs", "1", "--records", records]
    assert main([*argv, "--recipe", "paper"]) == 0
    assert "runs to do" in capsys.readouterr().out
    assert main(["fit", "pendulum", "--set", "recipe=paper"]) == 2
    assert "use --recipe instead" in capsys.readouterr().err


def test_params_of_a_gym_id_show_its_domain_parameters_and_mark_its_settings(capsys):
    assert main(["params", "Acrobot-v1"]) == 0
    out = capsys.readouterr().out
    assert "--domain-param NAME=VALUE parameters of Acrobot-v1" in out
    assert "  dt: 0.2  [set by Acrobot-v1; acrobot: 0.05]" in out
    assert "  variant: 'book'  [set by Acrobot-v1; acrobot: 'paper']" in out
    assert f"  noise_std: {math.sqrt(0.2)!r}  [set by Acrobot-v1" in out
    assert "  restarts: int, default 16  [set by Acrobot-v1; acrobot: 8]" in out
    assert "  evaluation_steps: int, default 500  [set by Acrobot-v1; acrobot: 3000]" in out
    assert "  m1: 1.0\n" in out  # the domain's own values, unmarked
    lines = [line for line in out.splitlines() if "[set by" in line]
    marked = {line.split(":")[0].split("(")[0].strip() for line in lines}
    task = gym_ids.get("Acrobot-v1")
    assert marked == set(task.defaults()) | set(dict(task.domain_params))


def test_table_dry_run_caps_the_speed_up_at_the_cores(monkeypatch, capsys, tmp_path):
    from torchdrcpi import threads

    monkeypatch.setattr(threads, "max_threads", lambda: 2)
    records = str(tmp_path / "runs.jsonl")
    argv = ["table", "--dry-run", "--domain", "pendulum", "--runs", "4", "--records", records]

    def estimate(out: str) -> str:
        line = next(x for x in out.splitlines() if "runs to do" in x)
        return line.split("estimated ")[1].split(" with")[0]

    assert main([*argv, "--workers", "2"]) == 0
    two = capsys.readouterr().out
    assert main([*argv, "--workers", "8"]) == 0
    eight = capsys.readouterr().out
    assert estimate(eight) == estimate(two)
    assert "--workers 8 on 2 CPU cores" in eight
    assert main([*argv, "--workers", "1"]) == 0
    assert estimate(capsys.readouterr().out) != estimate(two)
    assert main([*argv, "--set", "K=20"]) == 0
    assert "--set K may make each run faster or slower" in capsys.readouterr().out
