"""``python -m envopt.view``: runs :func:`envopt.view.cli.main` and exits with its status."""

import sys

from .cli import main

sys.exit(main())
