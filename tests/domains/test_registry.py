"""domains.register: a custom domain usable by name in fit, load_policy and the CLI."""

import pytest

import torchdrcpi
from tests.sizes import ONE_ATTEMPT
from tests.walk import Walk
from torchdrcpi import domains, load_policy
from torchdrcpi.cli import main


def test_register_makes_a_custom_domain_usable_by_name(tmp_path):
    domains.register("walk", Walk)
    try:
        assert "walk" in domains.available()
        assert domains.make("walk", step=0.5).params.step == 0.5
        result = torchdrcpi.fit("walk", algorithm="rcpi", progress=False, **ONE_ATTEMPT)
        assert result.domain.name == "walk"
        path = tmp_path / "walk.pt"
        result.policy.save(path)
        assert load_policy(path).domain.name == "walk"
        domains.register("walk", Walk)  # the same class again is fine
        with pytest.raises(ValueError, match="built-in"):
            domains.register("mountain_car", domains.MountainCar)
        with pytest.raises(ValueError, match="its own name"):
            domains.register("walker", Walk)
        with pytest.raises(TypeError, match="subclass"):
            domains.register("walk", object)
        assert main(["fit", "walk", "--quiet", "--set", "K=2", "--set", "U=10"]) == 0
    finally:
        domains._REGISTRY.pop("walk", None)
    assert "walk" not in domains.available()
