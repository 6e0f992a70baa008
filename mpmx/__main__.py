"""``python -m mpmx``: the same as the ``mpmx`` command."""
import sys

from mpmx.cli import main

sys.exit(main())
