"""``envopt.models``: the GNN actor and critic and the CNN designer, in :mod:`envopt.learn.models`
(the ``torch`` extra's side of the package). This alias keeps the names callers import from here."""

from .learn.models import GNN, CNNDesigner, ColumnScales, EdgeMLP, GNNActor, GNNCritic, Layout, Scales, count_parameters, distribution, mlp, split_observation

__all__ = [
    "CNNDesigner",
    "ColumnScales",
    "EdgeMLP",
    "GNN",
    "GNNActor",
    "GNNCritic",
    "Layout",
    "Scales",
    "count_parameters",
    "distribution",
    "mlp",
    "split_observation",
]
