import re

import pytest
import torch

from torchdrcpi import domains
from torchdrcpi.policies import RandomGridPolicy, SVMPolicy, load_policy
from torchdrcpi.svm import OneVsRestSVC


def _svm_policy(domain, seed=0):
    """An SVM policy fitted on a hand-made rule: action by the sign pattern of the state."""
    gen = torch.Generator().manual_seed(seed)
    states = domain.sample_uniform(300, gen)
    z = domain.scale(states)
    rule = torch.where(z[:, 0] > 0.2, 2, torch.where(z[:, 0] < -0.2, 0, 1))
    sets = [(z, torch.where(rule == a, 1.0, -1.0).to(z.dtype)) for a in range(domain.n_actions)]
    return SVMPolicy(domain, OneVsRestSVC(kernel="rbf", C=10.0, gamma=1.0).fit(sets)), rule, states


def test_random_grid_policy_is_deterministic_per_cell_and_seeded():
    pend = domains.make("pendulum")
    gen = torch.Generator().manual_seed(0)
    s = pend.sample_uniform(2000, gen)
    pi = RandomGridPolicy(pend, seed=5, resolution=4)
    a = pi(s)
    assert a.shape == (2000,) and a.dtype == torch.long
    assert set(a.unique().tolist()) == {0, 1, 2}
    # Same cell -> same action: nudging a state inside its cell changes nothing.
    cells = ((pend.scale(s) + 1) * 2).long().clamp(0, 3)
    same = cells[:, None, :].eq(cells[None, :, :]).all(-1)
    assert torch.equal(same & (a[:, None] != a[None, :]), torch.zeros_like(same))
    assert torch.equal(RandomGridPolicy(pend, seed=5, resolution=4)(s), a)
    assert not torch.equal(RandomGridPolicy(pend, seed=6, resolution=4)(s), a)
    with pytest.raises(ValueError, match="resolution"):
        RandomGridPolicy(pend, seed=0, resolution=0)


def test_svm_policy_learns_a_rule_and_handles_any_batch_size():
    mc = domains.make("mountain_car")
    pi, rule, states = _svm_policy(mc)
    assert (pi(states) == rule).double().mean() > 0.95
    assert pi(states[:1]).shape == (1,)
    assert pi(states[:0]).shape == (0,)
    big = mc.sample_uniform(70_000, torch.Generator().manual_seed(1))
    chunked = pi(big)  # more rows than one kernel block
    reference = pi.decision_function(big)  # the classifier's own kernel expansion
    assert torch.equal(chunked, reference.argmax(1))
    # the fast path's one-product exponent, block by block, gives the same values
    fast = torch.cat([pi._actor().decision(part)[0] for part in big.split(5000)])
    torch.testing.assert_close(fast, reference, rtol=0, atol=1e-12)


def test_save_load_round_trip_is_exact(tmp_path):
    mc = domains.make("mountain_car", noise_std=0.1)
    pi, _, states = _svm_policy(mc)
    path = tmp_path / "policy.pt"
    pi.save(path)
    loaded = load_policy(path)
    assert loaded.domain.name == "mountain_car" and loaded.domain.params.noise_std == 0.1
    assert torch.equal(loaded.decision_function(states), pi.decision_function(states))
    # The file holds plain data only: it loads with weights_only=True.
    torch.load(path, weights_only=True)


def test_load_rejects_corrupt_and_foreign_files(tmp_path):
    bad = tmp_path / "garbage.pt"
    bad.write_bytes(b"not a torch file at all")
    with pytest.raises(ValueError, match="not a readable"):
        load_policy(bad)
    other = tmp_path / "other.pt"
    torch.save({"weights": torch.zeros(3)}, other)
    with pytest.raises(ValueError, match="not a torchdrcpi policy"):
        load_policy(other)
    mc = domains.make("mountain_car")
    pi, _, _ = _svm_policy(mc)
    path = tmp_path / "p.pt"
    pi.save(path)
    payload = torch.load(path, weights_only=True)
    payload["version"] = 999
    torch.save(payload, path)
    with pytest.raises(ValueError, match="version 999"):
        load_policy(path)
    payload["version"] = 1
    del payload["classifier"]
    torch.save(payload, path)
    with pytest.raises(ValueError, match="corrupt"):
        load_policy(path)


def test_policies_reject_states_of_the_wrong_shape():
    mc = domains.make("mountain_car")
    pi, _, _ = _svm_policy(mc)
    for policy in (pi, RandomGridPolicy(mc, seed=0)):
        with pytest.raises(ValueError, match=r"shape \[N, 2\] \(x, x_dot\)"):
            policy(torch.zeros(4, 3, dtype=torch.float64))
        with pytest.raises(ValueError, match="shape"):
            policy(torch.zeros(2, dtype=torch.float64))


def test_load_onto_the_wrong_domain_is_refused(tmp_path):
    mc = domains.make("mountain_car")
    pi, _, _ = _svm_policy(mc)
    path = tmp_path / "mc.pt"
    pi.save(path)
    with pytest.raises(ValueError, match="trained on domain 'mountain_car'"):
        load_policy(path, domain=domains.make("pendulum"))
    assert load_policy(path, domain=domains.make("mountain_car", noise_std=0.0)).domain.name


def test_policies_reject_non_tensors():
    mc = domains.make("mountain_car")
    pi, _, _ = _svm_policy(mc)
    with pytest.raises(ValueError, match="must be a tensor"):
        pi([[0.0, 0.0]])


# ------------------------------------------------------------------ batching, type, files
def test_policies_batched_together_scale_by_their_own_state_box():
    """Two mountain-car domains that differ only in the state box: one classifier, so the
    scaled states alone decide the actions. Batched in one PolicySet, each block must act as
    its policy does alone (the batch used to scale every member with the first's box)."""
    from torchdrcpi.policies import PolicySet

    wide = domains.make("mountain_car")
    narrow = domains.make("mountain_car", x_min=-0.9, v_max=0.05)
    assert narrow.name == wide.name
    pi_wide, _, _ = _svm_policy(wide)
    pi_narrow = SVMPolicy(narrow, pi_wide.classifier)
    gen = torch.Generator().manual_seed(3)
    states = narrow.sample_uniform(400, gen)
    alone = [pi_wide(states), pi_narrow(states)]
    assert not torch.equal(alone[0], alone[1])  # the boxes matter for these states
    actor = PolicySet([pi_wide, pi_narrow]).actor(400, "cpu")
    together = actor(torch.cat([states, states]))
    assert torch.equal(together, torch.cat(alone))


def test_policy_type_and_repr():
    from torchdrcpi.policies import Policy

    mc = domains.make("mountain_car")
    pi, _, _ = _svm_policy(mc)
    grid = RandomGridPolicy(mc, seed=0, resolution=3)
    assert isinstance(pi, Policy) and isinstance(grid, Policy)
    n_sv = pi.n_support_vectors
    assert repr(pi) == f"SVMPolicy(domain='mountain_car', kernel='rbf', support_vectors={n_sv})"
    assert repr(grid) == "RandomGridPolicy(domain='mountain_car', resolution=3)"
    assert len(n_sv) == 3 and all(n > 0 for n in n_sv)


def _tamper(path, tmp_path, edit):
    from torchdrcpi.policies import _checksum

    payload = torch.load(path, weights_only=True)
    edit(payload)
    payload["checksum"] = _checksum(payload)  # a forger who knows the format
    out = tmp_path / "tampered.pt"
    torch.save(payload, out)
    return out


def _poly_policy(domain):
    gen = torch.Generator().manual_seed(1)
    z = domain.scale(domain.sample_uniform(200, gen))
    y = torch.where(z[:, 0] > 0, 1.0, -1.0).double()
    sets = [(z, y if a == 0 else -y) for a in range(domain.n_actions)]
    clf = OneVsRestSVC(kernel="poly", degree=2, gamma=1.0, coef0=1.0).fit(sets)
    return SVMPolicy(domain, clf)


@pytest.mark.parametrize(
    ("edit", "field"),
    [
        (lambda p: p["classifier"]["config"].update(coef0=1e300), "classifier.estimators[0]"),
        (lambda p: p["classifier"]["config"].update(degree=10**6), "classifier.estimators[0]"),
        (lambda p: p["classifier"]["config"].update(gamma=1e300), "classifier.estimators[0]"),
        (
            lambda p: p["classifier"]["estimators"][1]["dual_coef"].fill_(1e308),
            "classifier.estimators[1]",
        ),
    ],
)
def test_loader_refuses_a_kernel_that_overflows(tmp_path, edit, field):
    """Finite fields can still overflow every decision value: the loader runs the fit's test."""
    mc = domains.make("mountain_car")
    path = tmp_path / "p.pt"
    _poly_policy(mc).save(path)
    load_policy(path)  # the untouched file loads
    with pytest.raises(ValueError, match=re.escape(field) + " overflows"):
        load_policy(_tamper(path, tmp_path, edit))


def test_the_episode_engine_imports_the_policy_protocol_only():
    """Static import graph: the engine's module-level imports reach no classifier code, and
    svm/ and domains/ import no RL module."""
    import ast
    from pathlib import Path

    root = Path(__file__).resolve().parents[2] / "torchdrcpi"

    def module_imports(path):
        tree = ast.parse(path.read_text())
        for node in tree.body:  # module level only: lazy imports inside functions are fine
            if isinstance(node, ast.ImportFrom) and node.module:
                yield node.module
            elif isinstance(node, ast.Import):
                yield from (a.name for a in node.names)

    def reach(module, seen):
        if module in seen or not module.startswith("torchdrcpi"):
            return seen
        seen.add(module)
        if module.count(".") > 1:  # importing a.b.c runs a.b's __init__ first
            reach(module.rsplit(".", 1)[0], seen)
        rel = module.removeprefix("torchdrcpi").lstrip(".").replace(".", "/")
        for candidate in (root / f"{rel}.py", root / rel / "__init__.py"):
            if rel and candidate.exists():
                for m in module_imports(candidate):
                    reach(m, seen)
        return seen

    engine = reach("torchdrcpi.episodes", set())
    assert not any(m.startswith("torchdrcpi.svm") for m in engine), sorted(engine)
    assert "torchdrcpi.policies.svm" not in engine
    rl = ("episodes", "rollouts", "evaluation", "algorithms", "api", "policies", "boundary")
    for floor in ("svm", "domains"):
        for path in (root / floor).glob("*.py"):
            for m in module_imports(path):
                assert not any(m.startswith(f"torchdrcpi.{r}") for r in rl), (path.name, m)
