"""The domain API: registry, parameters, validation, noise, sampling, custom domains.

The physics against external references lives in ``test_domains_physics.py``.
"""

from __future__ import annotations

import math
import textwrap
from dataclasses import FrozenInstanceError, dataclass

import numpy as np
import pytest
import torch

from torchdrcpi import domains
from torchdrcpi.domains import Domain, base

NAMES = ["pendulum", "mountain_car", "acrobot"]
DEVICES = ["cpu"] + (["cuda"] if torch.cuda.is_available() else [])


def gen(seed: int = 0, device: str = "cpu") -> torch.Generator:
    return torch.Generator(device=device).manual_seed(seed)


# ------------------------------------------------------------------ registry
def test_available_lists_the_three_domains():
    # the paper's three, then gymnasium's
    assert domains.available() == [
        *NAMES,
        "cartpole",
        "pendulum_swingup",
        "mountain_car_continuous",
    ]


@pytest.mark.parametrize("name", NAMES)
def test_make_defaults(name):
    env = domains.make(name)
    assert isinstance(env, Domain)
    assert env.name == name
    assert env.dtype == torch.float64 and env.device == torch.device("cpu")
    assert env.n_actions == 3 == len(env.action_names)
    assert env.state_dim == len(env.state_names) == env.state_low.shape[0]
    assert bool((env.state_low < env.state_high).all())
    for t in (env.actions, env.state_low, env.state_high):
        assert t.dtype == torch.float64
    with pytest.raises(FrozenInstanceError):
        env.params.gamma = 0.5


def test_paper_defaults():
    pend, car, acro = (domains.make(n) for n in NAMES)
    assert pend.actions.tolist() == [-50.0, 0.0, 50.0]
    assert car.actions.tolist() == [-1.0, 0.0, 1.0]
    assert acro.actions.tolist() == [-1.0, 0.0, 1.0]
    assert (pend.gamma, car.gamma, acro.gamma) == (0.95, 0.99, 0.98)
    assert pend.noise_std == pytest.approx(math.sqrt(10.0))
    assert car.noise_std == pytest.approx(math.sqrt(0.2))
    assert acro.noise_std == pytest.approx(math.sqrt(0.2))
    assert (pend.params.dt, acro.params.dt) == (0.1, 0.05)
    assert pend.params.substeps == acro.params.substeps == 1
    assert acro.params.variant == "paper"
    assert pend.termination_is_success is False
    assert car.termination_is_success is True and acro.termination_is_success is True
    assert pend.action_names == ("-50 N", "0 N", "+50 N")
    assert car.action_names == ("left", "none", "right")
    assert pend.state_low.tolist() == [-math.pi / 2, -8.0]
    assert car.state_low.tolist() == [-1.2, -0.07] and car.state_high.tolist() == [0.5, 0.07]
    assert acro.state_high.tolist() == pytest.approx([math.pi, 4 * math.pi, math.pi, 9 * math.pi])


def test_params_override_and_float32():
    env = domains.make("acrobot", dtype=torch.float32, noise_std=0.0, variant="book", substeps=3)
    assert env.params.variant == "book" and env.params.substeps == 3 and env.noise_std == 0.0
    assert env.actions.dtype == torch.float32
    # the parameter dataclass can also be passed whole
    p = domains.PendulumParams(force=10.0)
    assert domains.Pendulum(p).actions.tolist() == [-10.0, 0.0, 10.0]


@pytest.mark.parametrize(
    ("name", "kwargs", "match"),
    [
        ("hopper", {}, "available"),
        ("pendulum", {"mass": 1.0}, "allowed"),
        ("pendulum", {"dt": -0.1}, "dt"),
        ("pendulum", {"dt": 0.0}, "dt"),
        ("mountain_car", {"noise_std": -1.0}, "noise_std"),
        ("mountain_car", {"gamma": 0.0}, "gamma"),
        ("acrobot", {"gamma": 1.5}, "gamma"),
        ("acrobot", {"variant": "nips"}, "paper"),
        ("acrobot", {"substeps": 0}, "substeps"),
        ("acrobot", {"substeps": 2.5}, "substeps"),
        ("acrobot", {"m1": -1.0}, "m1"),
        ("pendulum", {"noise_std": "loud"}, "number"),
        ("pendulum", {"g": float("nan")}, "finite"),
        ("pendulum", {"dtype": torch.int64}, "dtype"),
    ],
)
def test_make_rejects_bad_names_and_params(name, kwargs, match):
    with pytest.raises(ValueError, match=match):
        domains.make(name, **kwargs)


# ---------------------------------------------------------------- validation
@pytest.fixture
def car():
    return domains.make("mountain_car", noise_std=0.0)


def test_step_shapes_and_types(car):
    s = car.sample_uniform(7, gen())
    ns, r, done = car.step(s, torch.ones(7, dtype=torch.long))
    assert ns.shape == (7, 2) and r.shape == (7,) and done.shape == (7,)
    assert ns.dtype == r.dtype == torch.float64 and done.dtype == torch.bool
    # int32 indices work too; an empty batch is fine
    car.step(s, torch.ones(7, dtype=torch.int32))
    ns, r, done = car.step(s[:0], torch.zeros(0, dtype=torch.long))
    assert ns.shape == (0, 2)


def S(*shape, dtype=torch.float64, fill=0.0):
    return torch.full(shape, fill, dtype=dtype)


def A(*shape, dtype=torch.long, fill=0):
    return torch.full(shape, fill, dtype=dtype)


@pytest.mark.parametrize(
    ("states", "actions", "error", "match"),
    [
        (S(4, 3), A(4), ValueError, "shape"),
        (S(4), A(4), ValueError, "shape"),
        (S(4, 2), A(5), ValueError, "shape"),
        (S(4, 2), A(4, 1), ValueError, "shape"),
        (S(4, 2), A(4, dtype=torch.float32), TypeError, "integer"),
        (S(4, 2), A(4, dtype=torch.bool, fill=True), TypeError, "integer"),
        (S(4, 2), A(4, fill=3), ValueError, r"\[0, 3\)"),
        (S(4, 2), A(4, fill=-1), ValueError, r"\[0, 3\)"),
        (S(4, 2, fill=math.nan), A(4), ValueError, "NaN"),
        (S(4, 2, fill=math.inf), A(4), ValueError, "NaN"),
        (S(4, 2, dtype=torch.float32), A(4), TypeError, "dtype"),
        ([[0.0, 0.0]], A(1), TypeError, "Tensor"),
        (S(1, 2), [0], TypeError, "Tensor"),
    ],
)
def test_step_rejects_bad_inputs(car, states, actions, error, match):
    with pytest.raises(error, match=match):
        car.step(states, actions)


def test_step_rejects_device_mismatch(car):
    s = torch.zeros(2, 2, dtype=torch.float64, device="meta")
    with pytest.raises(ValueError, match=r"device|on meta"):
        car.step(s, torch.zeros(2, dtype=torch.long))


def test_generator_device_mismatch_is_clear():
    # "meta" stands in for an accelerator; make() refuses it, so it is set afterwards.
    env = domains.make("mountain_car")
    env.device = torch.device("meta")
    env.actions = env.actions.to("meta")
    with pytest.raises(ValueError, match="Generator"):
        env.controls(torch.zeros(2, dtype=torch.long, device="meta"), gen())


# --------------------------------------------------------------------- noise
@pytest.mark.parametrize("name", NAMES)
def test_noise_mean_and_std(name):
    env = domains.make(name)
    n = 200_000
    for a in range(3):
        u = env.controls(torch.full((n,), a), gen(a))
        sd = env.noise_std
        assert float(u.mean()) == pytest.approx(float(env.actions[a]), abs=5 * sd / math.sqrt(n))
        assert float(u.std()) == pytest.approx(sd, rel=0.01)


def test_noise_off_draws_nothing_and_is_exact():
    env = domains.make("acrobot", noise_std=0.0)
    g = gen(3)
    before = g.get_state()
    u = env.controls(torch.tensor([0, 1, 2, 2]), g)
    assert u.tolist() == [-1.0, 0.0, 1.0, 1.0]
    assert torch.equal(g.get_state(), before)


def test_step_applies_the_noisy_controls():
    """``step`` == deterministic ``transition`` on the controls drawn from the same seed."""
    env = domains.make("pendulum")
    s = env.sample_initial(50, gen(1))
    a = torch.randint(0, 3, (50,), generator=gen(2))
    expected = env.transition(s, env.controls(a, gen(9)))
    for x, y in zip(env.step(s, a, gen(9)), expected, strict=True):
        assert torch.equal(x, y)


@pytest.mark.parametrize("name", NAMES)
def test_same_seed_same_trajectory(name):
    env = domains.make(name)

    def rollout(seed):
        g = gen(seed)
        s = env.sample_initial(64, g)
        out = []
        for _ in range(20):
            a = torch.randint(0, env.n_actions, (64,), generator=g)
            s, r, done = env.step(s, a, g)
            out += [s, r, done]
        return out

    first, again, other = rollout(5), rollout(5), rollout(6)
    assert all(torch.equal(x, y) for x, y in zip(first, again, strict=True))
    assert not torch.equal(first[-3], other[-3])


# ----------------------------------------------------------------- sampling
@pytest.mark.parametrize("name", NAMES)
def test_sample_uniform_covers_the_box(name):
    env = domains.make(name)
    s = env.sample_uniform(20_000, gen())
    assert s.shape == (20_000, env.state_dim)
    assert bool((s >= env.state_low).all() and (s <= env.state_high).all())
    mid, half = (env.state_low + env.state_high) / 2, (env.state_high - env.state_low) / 2
    assert torch.allclose(s.mean(0), mid, atol=0.03 * float(half.max()))
    assert torch.allclose(s.amin(0), env.state_low, atol=1e-2 * float(half.max()))


def test_sample_initial_is_D():
    s = domains.make("pendulum").sample_initial(5000, gen())
    assert float(s.abs().max()) <= 0.2 and float(s.abs().max()) > 0.19
    s = domains.make("mountain_car").sample_initial(5000, gen())
    assert bool((s[:, 1] == 0).all())
    assert -0.6 <= float(s[:, 0].min()) < -0.59 and -0.41 < float(s[:, 0].max()) <= -0.4
    s = domains.make("acrobot").sample_initial(5000, gen())
    assert s.shape == (5000, 4) and 0.099 < float(s.abs().max()) <= 0.1


def test_sample_rejects_bad_n():
    with pytest.raises(ValueError, match="n must"):
        domains.make("pendulum").sample_uniform(-1)


@pytest.mark.parametrize("name", NAMES)
def test_scale_unscale(name):
    env = domains.make(name)
    corners = torch.stack((env.state_low, env.state_high))
    assert torch.allclose(env.scale(corners), torch.tensor([[-1.0], [1.0]]).double())
    s = env.sample_uniform(100, gen())
    z = env.scale(s)
    assert bool((z.abs() <= 1).all())
    assert torch.allclose(env.unscale(z), s, atol=1e-12)


# ------------------------------------------------------------ dtype / device
@pytest.mark.parametrize("device", DEVICES)
@pytest.mark.parametrize("name", NAMES)
def test_float32_matches_float64(name, device):
    e64 = domains.make(name, noise_std=0.0, device=device)
    e32 = domains.make(name, noise_std=0.0, device=device, dtype=torch.float32)
    s = e64.sample_uniform(500, gen(0, device))
    a = torch.randint(0, 3, (500,), generator=gen(1, device), device=device)
    n64, r64, d64 = e64.step(s, a)
    n32, r32, d32 = e32.step(s.float(), a)
    assert n32.dtype == r32.dtype == torch.float32 and n32.device == s.device
    ok = d64 == d32  # a state on the goal/failure boundary may flip in float32
    assert float(ok.double().mean()) > 0.99
    scale = e64.state_high - e64.state_low
    err = ((n64 - n32.double()).abs() / scale)[ok & (n64 - n32.double()).abs().lt(1.0).all(1)]
    assert float(err.max()) < 1e-4
    assert torch.equal(r64[ok].float(), r32[ok])


# ----------------------------------------------------------- custom domains
@dataclass(frozen=True)
class LineParams:
    speed: float = 0.5
    noise_std: float = 0.0
    gamma: float = 0.9

    def __post_init__(self):
        base.check_common_params(self)


class Line(Domain):
    """x' = x + speed * u; leaving [-1, 1] ends the episode with reward -1."""

    name = "line"
    state_names = ("x",)
    action_names = ("back", "forth")
    termination_is_success = False
    params_class = LineParams

    def __init__(self, params=None, *, device=None, dtype=None, **overrides):
        super().__init__(params, device=device, dtype=dtype, **overrides)
        self.actions = self.tensor([-1.0, 1.0])
        self.state_low, self.state_high = self.tensor([-1.0]), self.tensor([1.0])
        self.initial_low, self.initial_high = self.tensor([0.0]), self.tensor([0.0])

    def _transition(self, states, controls):
        x = states[:, 0] + self.params.speed * controls
        out = x.abs() > 1.0
        return x[:, None], -out.to(self.dtype), out


def test_custom_domain():
    env = Line(speed=0.75)
    s = env.sample_initial(3, gen())
    assert s.tolist() == [[0.0]] * 3
    s, r, done = env.step(s, torch.tensor([0, 1, 1]))
    assert s[:, 0].tolist() == [-0.75, 0.75, 0.75] and not bool(done.any())
    s, r, done = env.step(s, torch.tensor([0, 0, 1]))
    assert s[:, 0].tolist() == [-1.5, 0.0, 1.5]
    assert r.tolist() == [-1.0, 0.0, -1.0] and done.tolist() == [True, False, True]
    assert env.scale(torch.tensor([[0.5]], dtype=torch.float64)).item() == 0.5
    with pytest.raises(ValueError, match=r"\[0, 2\)"):
        env.step(s, torch.tensor([2, 0, 0]))
    with pytest.raises(ValueError, match="allowed"):
        Line(sped=1.0)
    noisy = Line(noise_std=0.1)
    assert noisy.controls(torch.ones(10_000, dtype=torch.long), gen()).std().item() > 0.09


def test_documented_example_runs():
    """The ~30-line example in ``base``'s docstring is real code."""
    doc = base.__doc__
    code = textwrap.dedent(doc.split("About thirty lines::")[1].split("The base class then")[0])
    assert len(code.strip().splitlines()) <= 35
    namespace: dict = {}
    exec(compile(code, "<base docstring>", "exec"), namespace)
    env = namespace["Walk"]()
    s = env.sample_uniform(100, gen())
    s2, r, done = env.step(s, torch.ones(100, dtype=torch.long), gen(1))
    assert s2.shape == (100, 1) and bool((r == done.double()).all())


def test_noise_is_the_same_across_dtypes():
    """Normals are drawn in float32 and cast, so both dtypes see the same noise."""
    a = torch.randint(0, 3, (1000,), generator=gen(0))
    u64 = domains.make("acrobot").controls(a, gen(7))
    u32 = domains.make("acrobot", dtype=torch.float32).controls(a, gen(7))
    assert torch.allclose(u64, u32.double(), atol=1e-6)


@pytest.mark.parametrize("dtype", [torch.int8, torch.int16, torch.uint8, torch.int32])
def test_any_integer_action_dtype_steps_like_int64(dtype):
    env = domains.make("mountain_car", noise_std=0.0)
    s = env.sample_uniform(np.int64(20), torch.Generator().manual_seed(0))  # numpy ints too
    a = torch.randint(0, 3, (20,), generator=torch.Generator().manual_seed(1))
    ref = env.step(s, a)
    out = env.step(s, a.to(dtype))
    for x, y in zip(out, ref, strict=True):
        assert torch.equal(x, y)


def test_transition_checks_its_inputs_unless_told_not_to():
    env = domains.make("mountain_car")
    s = env.sample_uniform(3, gen())
    u = env.actions.index_select(0, torch.tensor([0, 1, 2]))
    ref = env.transition(s, u)
    for x, y in zip(env.transition(s, u, validate=False), ref, strict=True):
        assert torch.equal(x, y)
    bad = u.clone()
    bad[1] = float("nan")
    with pytest.raises(ValueError, match="NaN"):
        env.transition(s, bad)
    env.transition(s, bad, validate=False)  # the hot path trusts its caller
    with pytest.raises(TypeError, match=r"torch.Generator"):
        env.check_generator(0)
