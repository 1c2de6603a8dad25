"""``python -m cli``: the ``cogvla`` command (cli/__init__.py)."""

import sys

from cli import main

sys.exit(main())
