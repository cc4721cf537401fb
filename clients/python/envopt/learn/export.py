"""Exports the policy of a training checkpoint as a torch-free ``.npz``.

    python -m envopt.export runs/online/checkpoint.pt policy.npz

An online checkpoint gives the GNN actor (``envopt-policy-1``, :class:`envopt.policy.PolicyFile`),
an offline one the CNN designer (``envopt-designer-1``, :class:`envopt.designer.DesignerFile`);
:func:`envopt.policy.load_policy` reads either. Needs torch to read the checkpoint; the file it
writes needs numpy alone. Exit status 2 when the checkpoint is missing or unreadable, or the
output cannot be written.
"""

import argparse
import os
import sys
from collections.abc import Sequence

from ..designer import DesignerFile
from ..policy import PolicyFile


def export(path: "str | os.PathLike[str]") -> PolicyFile | DesignerFile:
    """The policy file of a checkpoint: the GNN actor of an online one, the designer of an offline one."""
    from .checkpoint import policy_export

    scenario, weights, meta = policy_export(path)
    kind = DesignerFile if scenario == "offline" else PolicyFile
    return kind.exported(weights, meta, path)


def main(argv: Sequence[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m envopt.export", description=(__doc__ or "").split("\n\n")[0])
    p.add_argument("checkpoint", help="checkpoint.pt written by python -m envopt.train (either scenario)")
    p.add_argument("out", help="the .npz to write (replaced if it exists)")
    a = p.parse_args(argv)
    try:
        policy = export(a.checkpoint)
    except KeyError as e:
        print(f"envopt.export: {a.checkpoint} lacks {e} (not a complete checkpoint)", file=sys.stderr)
        return 2
    except RuntimeError as e:  # load_state_dict: weights that do not fit the checkpoint's own settings
        print(f"envopt.export: {a.checkpoint}: the weights do not fit its settings: {e}", file=sys.stderr)
        return 2
    except (FileNotFoundError, ValueError) as e:
        print(f"envopt.export: {e}", file=sys.stderr)
        return 2
    except ImportError as e:
        print(f"envopt.export: reading a checkpoint needs torch (the torch extra): {e}", file=sys.stderr)
        return 2
    try:
        policy.save(a.out)
    except OSError as e:
        print(f"envopt.export: cannot write {a.out}: {e.strerror or e}", file=sys.stderr)
        return 2
    what = f"K={policy.layers}, action_repeat={policy.action_repeat}" if isinstance(policy, PolicyFile) else f"designer, {policy.planes} planes"
    print(f"wrote {a.out}: {what}, {os.path.getsize(a.out)} bytes")
    return 0


if __name__ == "__main__":
    sys.exit(main())
