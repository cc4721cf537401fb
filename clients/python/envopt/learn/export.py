"""Exports the online policy of a training checkpoint as a torch-free ``.npz`` (``envopt.policy``).

    python -m envopt.export runs/online/checkpoint.pt policy.npz

Needs torch to read the checkpoint; the file it writes needs numpy alone
(``envopt.policy.PolicyFile.load``). Exit status 2 when the checkpoint is missing, unreadable or
offline (the CNN designer does not export), or the output cannot be written.
"""

import argparse
import os
import sys
from collections.abc import Sequence

from ..policy import PolicyFile


def main(argv: Sequence[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m envopt.export", description=(__doc__ or "").split("\n\n")[0])
    p.add_argument("checkpoint", help="checkpoint.pt written by python -m envopt.train (online scenario)")
    p.add_argument("out", help="the .npz to write (replaced if it exists)")
    a = p.parse_args(argv)
    try:
        policy = PolicyFile.from_checkpoint(a.checkpoint)
    except KeyError as e:
        print(f"envopt.export: {a.checkpoint} lacks {e} (not a complete online checkpoint)", file=sys.stderr)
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
    print(f"wrote {a.out}: K={policy.layers}, action_repeat={policy.action_repeat}, {os.path.getsize(a.out)} bytes")
    return 0


if __name__ == "__main__":
    sys.exit(main())
