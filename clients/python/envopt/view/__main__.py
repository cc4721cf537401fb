"""``python -m envopt.view``: runs :func:`envopt.view.hub.main` and exits with its status."""

import sys

from .hub import main

sys.exit(main())
