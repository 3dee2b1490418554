"""Make the shared strategies of these tests importable under ``--import-mode=importlib``.

The project runs pytest in importlib mode, which does not put test folders on ``sys.path``;
the entropy tests share one helper module, ``_entropy_strategies.py``, next to this file.
"""

from __future__ import annotations

import sys
from pathlib import Path

_HERE = str(Path(__file__).resolve().parent)
if _HERE not in sys.path:
    sys.path.insert(0, _HERE)
