"""TorchRL side: a native batched environment over the daemon (needs the `torch` extra)."""

from .env import EnvOptEnv

__all__ = ["EnvOptEnv"]
