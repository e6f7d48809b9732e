"""The dashboard's browser tests drive Chromium with the trace viewer tests' helper."""

import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "trace"))
