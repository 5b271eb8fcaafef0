"""The experiment tests fly the repository's Buzz controllers (buzz_scripts/),
also when the installed package is tested."""
from __future__ import annotations

import os
from pathlib import Path

os.environ.setdefault("PYBUZZ_SCRIPTS_DIR",
                      str(Path(__file__).resolve().parents[2] / "buzz_scripts"))
