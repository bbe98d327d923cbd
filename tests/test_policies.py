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
    chunked = pi(big)  # more rows than one decision chunk
    assert torch.equal(chunked, pi.decision_function(big).argmax(1))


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
