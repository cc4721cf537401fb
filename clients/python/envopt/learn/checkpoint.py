"""Training checkpoints (``envopt-checkpoint-1``): reading one, the networks of its settings, and
its online actor as the weights and metadata of a policy file (:class:`envopt.policy.PolicyFile`).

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


def actor_export(path: "str | os.PathLike[str]") -> tuple[dict[str, NDArray[np.float32]], JSONObject]:
    """The online actor of the checkpoint at ``path``: its weights (float32 arrays named as in its
    ``state_dict``) and the policy file's metadata after ``format`` (which
    :meth:`~envopt.policy.PolicyFile.from_checkpoint` puts first). ValueError for an offline (CNN)
    checkpoint."""
    state = load_checkpoint(path)
    config = C.TrainConfig.saved(state["config"], os.fspath(path))
    if config.scenario != "online":
        raise ValueError(f"{path} is a checkpoint of the {config.scenario} scenario (the CNN designer): only online (GNN) policies export")
    actor, _ = build_networks(config, state["world_spec"])
    actor.load_state_dict(state["policy"])  # the checkpoint must fit its own settings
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
    weights = {k: v.detach().cpu().numpy().astype(np.float32) for k, v in actor.state_dict().items()}
    return weights, meta


def designer_export(path: "str | os.PathLike[str]") -> tuple[dict[str, NDArray[np.float32]], JSONObject]:
    """The offline designer of the checkpoint at ``path``: its policy-side weights (the
    convolutions and the move logits; not the value head) and the designer file's metadata after
    ``format`` (:class:`envopt.designer.DesignerFile`). ValueError for an online checkpoint."""
    state = load_checkpoint(path)
    config = C.TrainConfig.saved(state["config"], os.fspath(path))
    if config.scenario != "offline":
        raise ValueError(f"{path} is a checkpoint of the {config.scenario} scenario (the GNN): it exports as a policy file, not a designer")
    designer, _ = build_networks(config, state["world_spec"])
    designer.load_state_dict(state["policy"])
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
    weights = {k: v.detach().cpu().numpy().astype(np.float32) for k, v in designer.state_dict().items() if not k.startswith("value_head.")}
    return weights, meta
