"""The meta-policy's network runs once per distinct observation: same values, same gradients."""

from __future__ import annotations

import pytest

torch = pytest.importorskip("torch")
spaces = pytest.importorskip("gymnasium.spaces")

from rl.hprl.agents import HprlCnn  # noqa: E402


def _batch(rows: int, distinct: int, seed: int) -> torch.Tensor:
    generator = torch.Generator().manual_seed(seed)
    pool = torch.rand(distinct, 8, 9, 11, generator=generator).round()
    return pool[torch.randint(0, distinct, (rows,), generator=generator)]


@pytest.mark.parametrize(("rows", "distinct"), [(128, 5), (16, 1), (7, 7), (1, 1)])
def test_deduplicated_forward_and_backward_equal_the_plain_network(rows, distinct):
    observations = _batch(rows, distinct, seed=rows + distinct)
    network = HprlCnn(spaces.Box(0, 1, shape=(8, 9, 11)))
    weights = torch.randn(rows, 64, generator=torch.Generator().manual_seed(3))

    def loss_and_grads(forward):
        network.zero_grad()
        features = forward(observations)
        (features * weights).sum().backward()
        return features.detach(), [p.grad.clone() for p in network.parameters()]

    fast, fast_grads = loss_and_grads(network)
    plain, plain_grads = loss_and_grads(lambda obs: network.net(obs.float()))
    assert torch.allclose(fast, plain, atol=1e-6)
    for got, want in zip(fast_grads, plain_grads, strict=True):
        assert torch.allclose(got, want, rtol=1e-4, atol=1e-5)


def test_rows_keep_their_own_features_when_observations_differ():
    observations = _batch(32, 4, seed=0)
    network = HprlCnn(spaces.Box(0, 1, shape=(8, 9, 11)))
    features = network(observations)
    for row in range(32):
        alone = network.net(observations[row : row + 1])
        assert torch.allclose(features[row], alone[0], atol=1e-6)
