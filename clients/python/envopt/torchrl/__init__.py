"""TorchRL side: native batched environments over the daemon (needs the `torch` extra)."""

from .env import EnvOptEnv
from .offline import OfflineEnvOptEnv

__all__ = ["EnvOptEnv", "OfflineEnvOptEnv"]
