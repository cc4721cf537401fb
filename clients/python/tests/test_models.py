"""The GNN policy and the CNN designer: shapes, permutation equivariance, locality, the
single-obstacle path, on real observations from the daemon and on random ones."""

import numpy as np
import pytest

torch = pytest.importorskip("torch")

from envopt.learn.models import CNNDesigner, GNNActor, GNNCritic, Layout, Scales, distribution, split_observation  # noqa: E402

LAYOUT = Layout()
MAX_AGENTS, MAX_OBSTACLES = LAYOUT.max_agents, LAYOUT.max_obstacles


def random_observations(B=3, M=10, seed=0):
    """Observations with the daemon's layout: random features, random neighbour masks."""
    g = torch.Generator().manual_seed(seed)
    obs = torch.randn(B, M, LAYOUT.width, generator=g)
    k = 6 + MAX_AGENTS * 8
    obs[..., k : k + MAX_AGENTS] = (torch.rand(B, M, MAX_AGENTS, generator=g) < 0.5).float()
    k += MAX_AGENTS + MAX_OBSTACLES * 6
    obs[..., k : k + MAX_OBSTACLES] = (torch.rand(B, M, MAX_OBSTACLES, generator=g) < 0.5).float()
    obs[..., 0:2] = torch.rand(B, M, 2, generator=g) * 10  # absolute positions in the 10 m world
    return obs


def randomized(module, seed=0):
    """Random weights everywhere (the actor's head starts at zero, which would make every
    comparison below trivially equal)."""
    g = torch.Generator().manual_seed(seed)
    with torch.no_grad():
        for p in module.parameters():
            p.copy_(torch.randn(p.shape, generator=g) * 0.3)
    return module


def masks(obs):
    _, _, mask, _ = split_observation(obs, LAYOUT, Scales())
    return mask


@pytest.mark.parametrize("layers", [1, 2])
def test_shapes(layers):
    obs = random_observations()
    loc, scale = GNNActor(layers=layers, hidden=16)(obs)
    assert loc.shape == scale.shape == (3, 10, 2)
    assert (scale > 0).all()
    for central in (True, False):
        assert GNNCritic(layers=layers, hidden=16, central=central)(obs).shape == (3, 10, 1)
    # Leading dimensions are free (time × worlds × obstacles) and the obstacle count varies.
    assert GNNActor(layers=layers, hidden=16)(random_observations(4, 18).reshape(2, 2, 18, -1))[0].shape == (2, 2, 18, 2)


def test_the_sparse_first_layer_is_the_dense_one():
    """GNN.local (edge lists of the listed slots) against GNN.local_dense (every slot, masked),
    values and gradients, with random weights, rows with no neighbour at all, and another layout."""
    for layout, scales in ((LAYOUT, Scales()), (Layout(3, 5), Scales(1.5, 0.2, (2.0, -1.0), 7.0))):
        gnn = randomized(GNNActor(layout, scales, hidden=16), seed=4).gnn
        g = torch.Generator().manual_seed(5)
        obs = torch.randn(6, 9, layout.width, generator=g) * 2
        k = 6 + layout.max_agents * 8
        obs[..., k : k + layout.max_agents] = (torch.rand(6, 9, layout.max_agents, generator=g) < 0.3).float()
        k2 = k + layout.max_agents + layout.max_obstacles * 6
        obs[..., k2 : k2 + layout.max_obstacles] = (torch.rand(6, 9, layout.max_obstacles, generator=g) < 0.3).float()
        obs[0, :, k : k + layout.max_agents] = 0.0
        obs[0, :, k2 : k2 + layout.max_obstacles] = 0.0
        obs[1, :, k : k + layout.max_agents] *= 0.5  # a mask is a weight: the same sum either way
        obs[1, :, k2 : k2 + layout.max_obstacles] *= 0.5
        sparse, dense = gnn.local(obs), gnn.local_dense(obs)
        assert torch.allclose(sparse, dense, atol=1e-6), (sparse - dense).abs().max()
        params = list(gnn.embed.parameters()) + list(gnn.message.parameters()) + list(gnn.update.parameters())
        gs = torch.autograd.grad(gnn.local(obs).square().sum(), params)
        gd = torch.autograd.grad(gnn.local_dense(obs).square().sum(), params)
        for a, b in zip(gs, gd, strict=True):
            assert torch.allclose(a, b, rtol=1e-4, atol=1e-5), (a - b).abs().max()
    # The message function of layers 2..K: its edge-list forward against the dense one.
    message = randomized(GNNActor(hidden=8, layers=2), seed=6).gnn.messages[0]
    h, x = torch.randn(4, 7, 8, generator=g), torch.randn(4, 7, 7, 10, generator=g)
    mask = (torch.rand(4, 7, 7, generator=g) < 0.4).float() * torch.rand(4, 7, 7, generator=g)
    assert torch.allclose(message(h, x, mask), message.dense(h, x, mask), atol=1e-6)


def test_wrong_width_is_refused():
    with pytest.raises(ValueError, match="width 97"):
        GNNActor()(torch.zeros(1, 10, 97))
    with pytest.raises(ValueError, match="at least 1 layer"):
        GNNActor(layers=0)


@pytest.mark.parametrize("layers", [1, 2])
def test_permuting_obstacles_permutes_outputs(layers):
    torch.manual_seed(1)
    actor, critic = randomized(GNNActor(layers=layers, hidden=16)), randomized(GNNCritic(layers=layers, hidden=16, central=True))
    obs = random_observations(M=12)
    perm = torch.randperm(12)
    loc, scale = actor(obs)
    ploc, pscale = actor(obs[:, perm])
    torch.testing.assert_close(ploc, loc[:, perm], rtol=1e-5, atol=1e-6)
    torch.testing.assert_close(pscale, scale[:, perm], rtol=1e-5, atol=1e-6)
    torch.testing.assert_close(critic(obs[:, perm]), critic(obs)[:, perm], rtol=1e-5, atol=1e-6)


def test_permuting_neighbours_leaves_actions_unchanged():
    torch.manual_seed(2)
    actor = randomized(GNNActor(hidden=16))
    obs = random_observations()
    loc, _ = actor(obs)
    agents = obs[..., 6 : 6 + MAX_AGENTS * 8].reshape(3, 10, MAX_AGENTS, 8)
    amask = obs[..., 6 + MAX_AGENTS * 8 : 6 + MAX_AGENTS * 9]
    perm = torch.tensor([2, 0, 3, 1])
    shuffled = obs.clone()
    shuffled[..., 6 : 6 + MAX_AGENTS * 8] = agents[..., perm, :].reshape(3, 10, -1)
    shuffled[..., 6 + MAX_AGENTS * 8 : 6 + MAX_AGENTS * 9] = amask[..., perm]
    torch.testing.assert_close(actor(shuffled)[0], loc, rtol=1e-5, atol=1e-6)


def test_masked_neighbours_are_ignored():
    """A padded slot (a body outside the radius is never listed) does not change any action."""
    torch.manual_seed(3)
    actor = randomized(GNNActor(hidden=16))
    obs = random_observations()
    loc, _ = actor(obs)
    noisy = obs.clone()
    mask = masks(obs)
    k = 6
    agents = noisy[..., k : k + MAX_AGENTS * 8].reshape(3, 10, MAX_AGENTS, 8)
    agents += 100.0 * (1 - mask[..., :MAX_AGENTS]).unsqueeze(-1)  # only the unlisted slots change
    noisy[..., k : k + MAX_AGENTS * 8] = agents.reshape(3, 10, -1)
    k += MAX_AGENTS * 9
    obstacles = noisy[..., k : k + MAX_OBSTACLES * 6].reshape(3, 10, MAX_OBSTACLES, 6)
    obstacles -= 50.0 * (1 - mask[..., MAX_AGENTS:]).unsqueeze(-1)
    noisy[..., k : k + MAX_OBSTACLES * 6] = obstacles.reshape(3, 10, -1)
    torch.testing.assert_close(actor(noisy)[0], loc)
    listed = obs.clone()
    listed[..., 6:8] += 5.0 * mask[..., :1]  # a listed agent's offset does matter
    assert not torch.allclose(actor(listed)[0], loc)


def test_one_layer_action_depends_on_own_observation_only():
    torch.manual_seed(4)
    actor = randomized(GNNActor(hidden=16))
    obs = random_observations()
    loc, _ = actor(obs)
    changed = obs.clone()
    changed[:, 1:] = torch.randn_like(changed[:, 1:])  # every other obstacle's view
    torch.testing.assert_close(actor(changed)[0][:, 0], loc[:, 0])
    assert not torch.allclose(actor(changed)[0][:, 1], loc[:, 1])


def test_two_layers_ignore_obstacles_beyond_the_radius():
    torch.manual_seed(5)
    actor = randomized(GNNActor(hidden=16, layers=2))
    obs = random_observations(B=1, M=3)
    obs[0, :, 0:2] = torch.tensor([[1.0, 1.0], [2.5, 1.0], [8.0, 8.0]])  # 0–1 within 2 m, 2 far
    loc, _ = actor(obs)
    far = obs.clone()
    far[0, 2, 2:] = torch.randn(LAYOUT.width - 2)
    torch.testing.assert_close(actor(far)[0][0, :2], loc[0, :2])
    near = obs.clone()
    near[0, 1, 2:] = torch.randn(LAYOUT.width - 2)
    assert not torch.allclose(actor(near)[0][0, 0], loc[0, 0]), "a neighbour within the radius must matter with 2 layers"


def test_act_one_equals_the_batched_forward(daemon):
    """On real observations from the daemon: each obstacle's own process gets the same action."""
    from envopt import Client

    c = Client(daemon.endpoint, timeout=5.0, connect_timeout=10.0)
    try:
        spec = c.create("w", "online_continuous", "[online]\nobstacles = 14\n")
        obs, _ = c.reset("w", 7)
    finally:
        c.close()
    actor = GNNActor(Layout.from_spec(spec), Scales.from_spec(spec), hidden=16)
    randomized(actor)
    high = float(spec["action"]["high"])
    batch = torch.tensor(obs).reshape(1, 14, -1)
    loc, scale = actor(batch)
    want = distribution(loc, scale, high).deterministic_sample[0]
    got = torch.stack([actor.act_one(obs[j], high) for j in range(14)])
    torch.testing.assert_close(got, want, rtol=1e-5, atol=1e-7)
    assert got.abs().max() <= high and got.abs().max() > 0
    with pytest.raises(ValueError, match="1-layer"):
        GNNActor(layers=2).act_one(obs[0], high)
    with pytest.raises(ValueError, match=r"shape \[D\]"):
        actor.act_one(obs, high)


def test_layout_from_spec_checks_the_width():
    spec = {"max_observed_agents": 4, "max_observed_obstacles": 8, "observation": {"width": 99}}
    with pytest.raises(ValueError, match="width 99"):
        Layout.from_spec(spec)


def test_cnn_designer():
    net = CNNDesigner()
    convs = [m for m in net.convs if isinstance(m, torch.nn.Conv2d)]
    assert len(convs) == 4 and all(c.out_channels == 25 and c.kernel_size == (2, 2) for c in convs)
    logits, value = net(torch.rand(6, 4, 8, 8))
    assert logits.shape == (6, 5) and value.shape == (6, 1)
    assert np.isfinite(logits.detach().numpy()).all()
