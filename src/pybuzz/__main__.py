"""``python -m pybuzz`` is the ``pybuzz`` command."""
import sys

from .cli import main

sys.exit(main())
