"""Policies of the paper's §IV-B: the decentralized GNN of the online scenario and the CNN
designer of the offline one, in plain torch.

**GNN** (online). Each obstacle is a node; its edges go to the agents and obstacles listed in its
own local observation (those within the communication radius, see the daemon's observation
layout). One layer computes, for obstacle i with neighbours N_i,

    h_i = F_u( e_i, Σ_{j ∈ N_i} F_m(e_i, x_j) ),    e_i = F_e(own_i)

where ``x_j`` carries the neighbour's features relative to i (the edge attribute: its offset and
velocity) and a type flag (agent or obstacle). The daemon sends the neighbours as padded
lists with masks; the first layer gathers the listed slots into an edge list and sums their
messages back with ``index_add_`` (an observation fills 14 % of its slots at 10 obstacles, so the
dense masked sum did five times the work; ``GNN.local_dense`` keeps it as the reference). No
graph library is needed. Layers 2..K exchange the
hidden states between obstacles that lie within the communication radius of each other (one
communication round per layer); with K = 1 (the paper's choice and the default) an obstacle's
action depends on its own observation alone, which :meth:`GNNActor.act_one` uses.

Weights are shared across obstacles, so one network runs on any number of them. The actor head
gives the location and scale of a tanh-squashed Gaussian over the desired velocity. The critic
is either local (IPPO: V(h_i)) or centralized (MAPPO: V(h_i, mean_j h_j) over the world's
obstacles); both are offered, the default is centralized (the team reward is shared).

**CNN** (offline): 4 convolutional layers of 25 channels with 2×2 kernels (paper §V-A) over the
occupancy planes of the grid, then a linear head over the 5 moves of the obstacle whose turn it
is, and a value head.
"""

from dataclasses import dataclass
from typing import TYPE_CHECKING, Self

import torch
from numpy.typing import ArrayLike
from torch import nn

# The observation row's layout comes from the torch-free layout module, the one place that knows
# it (NEIGHBOUR: dx, dy, vx, vy, 4 type-specific values, is_agent).
from ..layout import AGENT, NEIGHBOUR, OBSTACLE, OWN, split_rows, within_graph

if TYPE_CHECKING:
    from torchrl.modules import TanhNormal

    from ..protocol import JSONObject


@dataclass(frozen=True)
class Layout:
    """Sizes of the online observation (as the daemon's spec reports them)."""

    max_agents: int = 4
    max_obstacles: int = 8

    @property
    def width(self) -> int:
        return OWN + self.max_agents * (AGENT + 1) + self.max_obstacles * (OBSTACLE + 1)

    @classmethod
    def from_spec(cls, spec: "JSONObject") -> Self:
        layout = cls(int(spec["max_observed_agents"]), int(spec["max_observed_obstacles"]))
        width = int(spec["observation"]["width"])
        if layout.width != width:
            raise ValueError(f"observation width {width} does not match the layout {layout} (width {layout.width})")
        return layout


@dataclass(frozen=True)
class Scales:
    """Feature scales: positions by the communication radius, velocities by the speed limit."""

    radius: float = 2.0
    speed: float = 0.1
    center: tuple[float, float] = (5.0, 5.0)
    extent: float = 5.0

    @classmethod
    def from_spec(cls, spec: "JSONObject") -> Self:
        x0, y0, x1, y1 = spec["bounds"]
        return cls(float(spec["communication_radius"]), float(spec["action"]["high"]), ((x0 + x1) / 2, (y0 + y1) / 2), max(x1 - x0, y1 - y0) / 2)


def mlp(inputs: int, hidden: int, outputs: int, depth: int = 2) -> nn.Sequential:
    """``depth`` linear layers with tanh between them."""
    layers: list[nn.Module] = []
    width = inputs
    for _ in range(depth - 1):
        layers += [nn.Linear(width, hidden), nn.Tanh()]
        width = hidden
    layers.append(nn.Linear(width, outputs))
    return nn.Sequential(*layers)


def split_observation(obs: torch.Tensor, layout: Layout, scales: Scales) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor]:
    """Flat observations [..., D] → (own [..., 6], neighbours [..., A+O, 9], mask [..., A+O], position [..., 2])."""
    if obs.shape[-1] != layout.width:
        raise ValueError(f"observations have width {obs.shape[-1]}, the layout needs {layout.width}")
    own, agents, agent_mask, obstacles, obstacle_mask = split_rows(obs, layout.max_agents, layout.max_obstacles)
    r, v = scales.radius, scales.speed
    cx, cy = scales.center
    position = own[..., 0:2]
    own_n = torch.cat([(own[..., 0:1] - cx) / scales.extent, (own[..., 1:2] - cy) / scales.extent, own[..., 2:4] / v, own[..., 4:6] / r], -1)
    # agents: offset, velocity, goal offset (scaled by the world's extent), radius, arrived
    a = torch.cat(
        [
            agents[..., 0:2] / r,
            agents[..., 2:4] / v,
            agents[..., 4:6] / scales.extent,
            agents[..., 6:7] / r,
            agents[..., 7:8],
            torch.ones_like(agents[..., :1]),
        ],
        -1,
    )
    zero = torch.zeros_like(obstacles[..., :2])
    o = torch.cat([obstacles[..., 0:2] / r, obstacles[..., 2:4] / v, obstacles[..., 4:6] / r, zero, torch.zeros_like(obstacles[..., :1])], -1)
    neighbours = torch.cat([a, o], -2)
    mask = torch.cat([agent_mask, obstacle_mask], -1)
    return own_n, neighbours, mask, position


class ColumnScales:
    """The divisors of :func:`split_observation` as vectors over the raw columns of each part of a
    row (own, agent slot, obstacle slot), cached per device and dtype; dividing by them gives the
    same values bit for bit as the reference's slice-by-slice divisions."""

    def __init__(self, scales: Scales) -> None:
        r, v, e = scales.radius, scales.speed, scales.extent
        self.vectors = (
            torch.tensor([*scales.center, 0.0, 0.0, 0.0, 0.0], dtype=torch.float64),  # own: shift
            torch.tensor([e, e, v, v, r, r], dtype=torch.float64),  # own: position, velocity, goal offset
            torch.tensor([r, r, v, v, e, e, r, 1.0], dtype=torch.float64),  # agent: offset, velocity, goal offset, radius, arrived
            torch.tensor([r, r, v, v, r, r], dtype=torch.float64),  # obstacle: offset, velocity, half extents
        )
        self._cache: dict[tuple[torch.device, torch.dtype], tuple[torch.Tensor, ...]] = {}

    def like(self, x: torch.Tensor) -> tuple[torch.Tensor, ...]:
        key = (x.device, x.dtype)
        if key not in self._cache:
            self._cache[key] = tuple(t.to(x) for t in self.vectors)
        return self._cache[key]


class EdgeMLP(nn.Module):
    """The message function F_m(h_i, x_ij) = W2 tanh(W1 [h_i; x_ij] + b1) + b2, summed over the
    masked neighbours j. W2 is linear, so it is applied once to the sum rather than per edge
    (Σ_j W2 z_j + b2 = W2 Σ_j z_j + n_i b2): the same function at a fraction of the cost, since
    only the first layer runs per edge.

    The first layer runs on the listed neighbours only: the slots whose mask is not zero are
    gathered into an edge list, and their terms summed back per node with ``index_add_``. An
    observation fills 14 % of its slots at 10 obstacles and 23 % at 18 (measured on training
    batches), so this does a fifth of the dense work; :meth:`dense` is the same function over
    every slot, kept as the reference the tests compare with."""

    def __init__(self, node: int, edge: int, hidden: int, out: int) -> None:
        super().__init__()
        self.node = nn.Linear(node, hidden)
        self.edge = nn.Linear(edge, hidden, bias=False)
        self.out = nn.Linear(hidden, out)

    def forward(self, h: torch.Tensor, x: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
        """h [..., node], x [..., N, edge], mask [..., N] → Σ_j mask_j F_m(h, x_j)  [..., out]."""
        slots = x.shape[-2]
        hn = self.node(h)
        weights = mask.reshape(-1)
        edges = weights.nonzero().squeeze(-1)
        nodes = torch.div(edges, slots, rounding_mode="floor")
        pre = self.edge(x.reshape(-1, x.shape[-1]).index_select(0, edges))
        return self.edges(hn, nodes, pre, weights.index_select(0, edges), mask.sum(-1, keepdim=True))

    def edges(self, hn: torch.Tensor, nodes: torch.Tensor, pre: torch.Tensor, weights: torch.Tensor, count: torch.Tensor) -> torch.Tensor:
        """The sum over an edge list: ``hn`` = W1's node term per node [..., hidden], and per edge
        its node's flat index ``nodes`` [E], its edge term ``pre`` [E, hidden] and its mask
        ``weights`` [E]; ``count`` [..., 1] the nodes' mask sums (for W2's bias) → [..., out]."""
        flat = hn.reshape(-1, hn.shape[-1])
        z = torch.tanh(flat.index_select(0, nodes) + pre) * weights.unsqueeze(-1)
        total = flat.new_zeros(flat.shape).index_add_(0, nodes, z).reshape(hn.shape)
        return nn.functional.linear(total, self.out.weight) + count * self.out.bias

    def dense(self, h: torch.Tensor, x: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
        """:meth:`forward` computed over every slot, masked afterwards."""
        z = torch.tanh(self.node(h).unsqueeze(-2) + self.edge(x))
        total = (z * mask.unsqueeze(-1)).sum(-2)
        return nn.functional.linear(total, self.out.weight) + mask.sum(-1, keepdim=True) * self.out.bias


class GNN(nn.Module):
    """The message-passing encoder: observations [..., M, D] → node features [..., M, hidden]."""

    def __init__(self, layout: Layout = Layout(), scales: Scales = Scales(), hidden: int = 64, layers: int = 1) -> None:
        super().__init__()
        if layers < 1:
            raise ValueError(f"a GNN needs at least 1 layer, got {layers}")
        self.layout, self.scales, self.hidden, self.layers = layout, scales, hidden, layers
        self.columns = ColumnScales(scales)
        self.embed = mlp(OWN, hidden, hidden)
        self.message = EdgeMLP(hidden, NEIGHBOUR, hidden, hidden)
        self.update = mlp(2 * hidden, hidden, hidden)
        # Layers 2..K: messages between obstacles within the communication radius, the edge
        # attribute being the neighbour's hidden state and offset.
        self.messages = nn.ModuleList(EdgeMLP(hidden, hidden + 2, hidden, hidden) for _ in range(layers - 1))
        self.updates = nn.ModuleList(mlp(2 * hidden, hidden, hidden) for _ in range(layers - 1))

    def local(self, obs: torch.Tensor) -> torch.Tensor:
        """The first layer, per obstacle from its own observation only: [..., D] → [..., hidden].

        :meth:`local_dense` over the listed neighbours only: the agent and obstacle slots whose
        mask is set are gathered from the raw rows into two edge lists, scaled, and passed through
        the message function's first layer; the edge feature's constant columns (1 for an agent,
        0 for an obstacle's three unused ones) enter as a column of the weight instead of as
        data. No [..., A+O, 9] tensor is built: an observation fills 14 % of its slots at 10
        obstacles and 23 % at 18 (measured on training batches)."""
        layout = self.layout
        if obs.shape[-1] != layout.width:
            raise ValueError(f"observations have width {obs.shape[-1]}, the layout needs {layout.width}")
        shift, own_scale, agent_scale, obstacle_scale = self.columns.like(obs)
        own, agents, agent_mask, obstacles, obstacle_mask = split_rows(obs, layout.max_agents, layout.max_obstacles)
        e = self.embed((own - shift) / own_scale)
        message = self.message
        am, om = agent_mask.reshape(-1), obstacle_mask.reshape(-1)
        ae, oe = am.nonzero().squeeze(-1), om.nonzero().squeeze(-1)
        w = message.edge.weight  # [hidden, NEIGHBOUR]: agent columns 0..8 (8 = is_agent), obstacle columns 0..5
        xa = agents.reshape(-1, AGENT).index_select(0, ae) / agent_scale
        xo = obstacles.reshape(-1, OBSTACLE).index_select(0, oe) / obstacle_scale
        pre = torch.cat([nn.functional.linear(xa, w[:, :AGENT]) + w[:, AGENT], nn.functional.linear(xo, w[:, :OBSTACLE])], 0)
        nodes = torch.cat([torch.div(ae, layout.max_agents, rounding_mode="floor"), torch.div(oe, layout.max_obstacles, rounding_mode="floor")])
        weights = torch.cat([am.index_select(0, ae), om.index_select(0, oe)])
        count = agent_mask.sum(-1, keepdim=True) + obstacle_mask.sum(-1, keepdim=True)
        m = message.edges(message.node(e), nodes, pre, weights, count)
        return torch.tanh(self.update(torch.cat([e, m], -1)))

    def local_dense(self, obs: torch.Tensor) -> torch.Tensor:
        """:meth:`local` over every slot of the padded rows (the reference the tests compare with)."""
        own, neighbours, mask, _ = split_observation(obs, self.layout, self.scales)
        e = self.embed(own)
        return torch.tanh(self.update(torch.cat([e, self.message.dense(e, neighbours, mask)], -1)))

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        h = self.local(obs)
        if self.layers == 1:
            return h
        # Obstacle graph from the absolute positions in the observations (rows of one world): the
        # obstacles each one's observation lists (within the radius, the nearest max_obstacles),
        # so that the workers, which hear exactly those, run the same network.
        position = obs[..., 0:2]
        offset = (position.unsqueeze(-3) - position.unsqueeze(-2)) / self.scales.radius  # [..., i, j, 2] = p_j − p_i
        m = obs.shape[-2]
        adjacency = within_graph(offset, self.layout.max_obstacles).to(h.dtype)
        for message, update in zip(self.messages, self.updates, strict=True):
            hj = h.unsqueeze(-3).expand(*h.shape[:-2], m, m, self.hidden)
            h = torch.tanh(update(torch.cat([h, message(h, torch.cat([hj, offset], -1), adjacency)], -1)))
        return h


class GNNActor(nn.Module):
    """Observations [..., M, D] → (loc [..., M, 2], scale [..., M, 2]) of a tanh-normal velocity."""

    def __init__(self, layout: Layout = Layout(), scales: Scales = Scales(), hidden: int = 64, layers: int = 1, min_scale: float = 1e-3) -> None:
        super().__init__()
        self.gnn = GNN(layout, scales, hidden, layers)
        self.head = nn.Linear(hidden, 4)
        self.min_scale = min_scale
        nn.init.zeros_(self.head.weight)
        with torch.no_grad():  # start near the zero velocity with a moderate spread
            self.head.bias.copy_(torch.tensor([0.0, 0.0, -0.5, -0.5]))

    def params(self, h: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """Node features [..., hidden] → (loc, scale) [..., 2]."""
        out = self.head(h)
        return out[..., :2], nn.functional.softplus(out[..., 2:]) + self.min_scale

    def forward(self, obs: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        return self.params(self.gnn(obs))

    def act_one(self, observation: ArrayLike | torch.Tensor, high: float) -> torch.Tensor:
        """One obstacle's deterministic desired velocity [2] from its own observation [D] alone
        (the path each obstacle's own process runs; needs K = 1)."""
        if self.gnn.layers != 1:
            raise ValueError(f"act_one needs a 1-layer GNN: with {self.gnn.layers} layers an obstacle also needs its neighbours' layer outputs")
        obs = torch.as_tensor(observation, dtype=torch.float32)
        if obs.ndim != 1:
            raise ValueError(f"act_one takes one observation of shape [D], got {tuple(obs.shape)}")
        with torch.no_grad():
            loc, scale = self.params(self.gnn.local(obs))
            return distribution(loc, scale, high).deterministic_sample  # pyright: ignore[reportReturnType] -- torchrl leaves it unannotated, inferred as optional; a TanhNormal's is a tensor


def distribution(loc: torch.Tensor, scale: torch.Tensor, high: float) -> "TanhNormal":
    """The action distribution the trainer uses: TorchRL's tanh-normal on [−high, high]."""
    from torchrl.modules import TanhNormal

    return TanhNormal(loc, scale, low=-high, high=high)  # pyright: ignore[reportArgumentType] -- torchrl annotates numbers.Number, which float does not satisfy for a type checker


class GNNCritic(nn.Module):
    """Values [..., M, 1]: local (IPPO) from h_i, or centralized (MAPPO) from (h_i, mean_j h_j)."""

    def __init__(self, layout: Layout = Layout(), scales: Scales = Scales(), hidden: int = 64, layers: int = 1, central: bool = True) -> None:
        super().__init__()
        self.gnn = GNN(layout, scales, hidden, layers)
        self.central = central
        self.value = mlp(2 * hidden if central else hidden, hidden, 1)

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        h = self.gnn(obs)
        if self.central:
            h = torch.cat([h, h.mean(-2, keepdim=True).expand_as(h)], -1)
        return self.value(h)


class CNNDesigner(nn.Module):
    """Offline designer: planes [..., C, H, W] → (logits over 5 moves [..., 5], value [..., 1])."""

    def __init__(self, channels: int = 4, size: int = 8, features: int = 25, layers: int = 4, moves: int = 5) -> None:
        super().__init__()
        convs: list[nn.Module] = []
        c, s = channels, size
        for _ in range(layers):
            convs += [nn.Conv2d(c, features, kernel_size=2), nn.ReLU()]
            c, s = features, s - 1
        if s < 1:
            raise ValueError(f"{layers} 2×2 convolutions do not fit a {size}×{size} grid")
        self.convs = nn.Sequential(*convs)
        self.flat = features * s * s
        self.policy = nn.Linear(self.flat, moves)
        self.value_head = nn.Linear(self.flat, 1)

    def features(self, planes: torch.Tensor) -> torch.Tensor:
        """Planes [..., C, H, W] → flattened convolution features [..., F]."""
        lead = planes.shape[:-3]
        x = self.convs(planes.reshape(-1, *planes.shape[-3:]))
        return x.reshape(*lead, self.flat)

    def forward(self, planes: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        f = self.features(planes)
        return self.policy(f), self.value_head(f)


def count_parameters(module: nn.Module) -> int:
    return sum(p.numel() for p in module.parameters())
