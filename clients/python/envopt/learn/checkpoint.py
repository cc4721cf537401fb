"""Training checkpoints (``envopt-checkpoint-1``): reading one, the networks of its settings, and
its policy as the weights and metadata of a policy file (the online actor:
:class:`envopt.policy.PolicyFile`; the offline designer: :class:`envopt.designer.DesignerFile`).

Needs torch to run, not to import: torch and :mod:`envopt.learn.models` are imported where they
are used, so that :mod:`envopt.policy` can hand these names on without importing torch.
"""

import os
from typing import Any

import numpy as np
from numpy.typing import NDArray

from ..protocol import JSONObject, is_json_object
from . import config as C

CHECKPOINT_FORMAT = "envopt-checkpoint-1"


def load_checkpoint(path: "str | os.PathLike[str]") -> JSONObject:
    """A training checkpoint (``envopt-checkpoint-1``) as a dict; FileNotFoundError or ValueError."""
    import torch

    try:
        state = torch.load(path, map_location="cpu", weights_only=False)
    except FileNotFoundError:
        raise FileNotFoundError(f"no checkpoint at {path}") from None
    except Exception as e:
        raise ValueError(f"{path} is not a readable envopt checkpoint: {e}") from None
    if not is_json_object(state) or state.get("format") != CHECKPOINT_FORMAT:
        raise ValueError(f"{path} is not an envopt checkpoint (format {state.get('format') if is_json_object(state) else type(state).__name__})")
    return state


def build_networks(config: C.TrainConfig, spec: JSONObject) -> tuple[Any, Any]:
    """The policy and critic networks (plain torch modules) of a :class:`~envopt.learn.config.TrainConfig` for a world spec."""
    from .models import CNNDesigner, GNNActor, GNNCritic, Layout, Scales

    if config.scenario == "online":
        layout, scales = Layout.from_spec(spec), Scales.from_spec(spec)
        policy = GNNActor(layout, scales, config.hidden, config.layers)
        critic = GNNCritic(layout, scales, config.hidden, config.layers, central=config.critic == "central")
        return policy, critic
    grid: JSONObject = spec.get("grid") or {}
    planes = int(grid.get("planes", 4))  # specs before the per-agent planes had 4
    cells = int(spec["observation"]["width"]) // planes
    size = int(round(cells**0.5))
    if size * size * planes != int(spec["observation"]["width"]):
        raise ValueError(f"the offline observation ({spec['observation']['width']} values) is not {planes} square planes")
    return CNNDesigner(planes, size), CNNDesigner(planes, size)


Weights = dict[str, "NDArray[np.float32]"]


def _trained(state: JSONObject, path: "str | os.PathLike[str]") -> tuple[C.TrainConfig, Any]:
    """The settings of a loaded checkpoint and its policy network with the trained weights."""
    config = C.TrainConfig.saved(state["config"], os.fspath(path))
    policy, _ = build_networks(config, state["world_spec"])
    policy.load_state_dict(state["policy"])  # the checkpoint must fit its own settings
    return config, policy


def _float32(module: Any, skip: str = "") -> Weights:  # noqa: ANN401 (a torch module; torch is not imported here)
    return {k: v.detach().cpu().numpy().astype(np.float32) for k, v in module.state_dict().items() if not (skip and k.startswith(skip))}


def _actor_file(state: JSONObject, config: C.TrainConfig, actor: Any) -> tuple[Weights, JSONObject]:  # noqa: ANN401
    layout, scales = actor.gnn.layout, actor.gnn.scales
    meta = {
        "scenario": config.scenario,
        "layers": config.layers,
        "hidden": config.hidden,
        "action_repeat": config.action_repeat,
        "high": float(state["world_spec"]["action"]["high"]),
        "layout": {"max_agents": layout.max_agents, "max_obstacles": layout.max_obstacles, "width": layout.width},
        "scales": {"radius": scales.radius, "speed": scales.speed, "center": list(scales.center), "extent": scales.extent},
        "world_spec": state["world_spec"],
        "frames": int(state.get("frames", 0)),
        "config": config.as_dict(),
    }
    return _float32(actor), meta


def _designer_file(state: JSONObject, config: C.TrainConfig, designer: Any) -> tuple[Weights, JSONObject]:  # noqa: ANN401
    grid: JSONObject = state["world_spec"].get("grid") or {}
    meta = {
        "scenario": "offline",
        "planes": int(grid.get("planes", 4)),
        "size": int(round((int(state["world_spec"]["observation"]["width"]) // int(grid.get("planes", 4))) ** 0.5)),
        "features": int(designer.convs[0].out_channels),
        "layers": len(designer.convs) // 2,
        "config": config.as_dict(),
        "world_spec": state["world_spec"],
        "frames": int(state.get("frames", 0)),
    }
    return _float32(designer, skip="value_head."), meta  # the policy side only


def policy_export(path: "str | os.PathLike[str]") -> tuple[str, Weights, JSONObject]:
    """The scenario of the checkpoint at ``path`` and its policy as a policy file's weights and
    metadata after ``format``: the GNN actor of an online one (:class:`envopt.policy.PolicyFile`),
    the designer of an offline one, its convolutions and move logits without the value head
    (:class:`envopt.designer.DesignerFile`). Reads the checkpoint once."""
    state = load_checkpoint(path)
    config, policy = _trained(state, path)
    weights, meta = (_actor_file if config.scenario == "online" else _designer_file)(state, config, policy)
    return config.scenario, weights, meta


def actor_export(path: "str | os.PathLike[str]") -> tuple[Weights, JSONObject]:
    """:func:`policy_export` of an online checkpoint; ValueError for an offline (CNN) one."""
    scenario, weights, meta = policy_export(path)
    if scenario != "online":
        raise ValueError(f"{path} is a checkpoint of the {scenario} scenario (the CNN designer): only online (GNN) policies export")
    return weights, meta


def designer_export(path: "str | os.PathLike[str]") -> tuple[Weights, JSONObject]:
    """:func:`policy_export` of an offline checkpoint; ValueError for an online one."""
    scenario, weights, meta = policy_export(path)
    if scenario != "offline":
        raise ValueError(f"{path} is a checkpoint of the {scenario} scenario (the GNN): it exports as a policy file, not a designer")
    return weights, meta
