"""BenchMARL side: envopt's scenarios as a BenchMARL environment (needs ``benchmarl``).

    from benchmarl.algorithms import MappoConfig
    from benchmarl.experiment import Experiment, ExperimentConfig
    from benchmarl.models.mlp import MlpConfig
    from envopt.benchmarl import EnvOptTask

    experiment = Experiment(
        task=EnvOptTask.ONLINE.get_from_yaml(),  # conf/online.yaml: endpoint, spawn_daemon, obstacles, ...
        algorithm_config=MappoConfig.get_from_yaml(),
        model_config=MlpConfig.get_from_yaml(),
        critic_model_config=MlpConfig.get_from_yaml(),
        seed=0,
        config=ExperimentConfig.get_from_yaml(),
    )
    experiment.run()

``EnvOptTask.ONLINE``: the obstacles of :class:`envopt.torchrl.EnvOptEnv` in the group
``"agents"``, continuous actions. ``EnvOptTask.OFFLINE``: the designer of the offline scenario,
one agent in ``"agents"`` (:class:`OfflineDesignerEnv`), discrete actions. Tested with
BenchMARL 1.5.2 (torchrl 0.11.1); ``import envopt`` never imports this package.
"""

try:
    import benchmarl  # noqa: F401
except ImportError as err:  # pragma: no cover (the message is the point)
    raise ImportError("envopt.benchmarl needs BenchMARL: pip install benchmarl==1.5.2 (it wants torchrl>=0.10,<0.12)") from err

from .designer import OfflineDesignerEnv
from .task import CONF, EnvOptTask, EnvOptTaskClass, OfflineConfig, OnlineConfig

__all__ = ["CONF", "EnvOptTask", "EnvOptTaskClass", "OfflineConfig", "OfflineDesignerEnv", "OnlineConfig"]
