"""Start-up file (``PYTHONSTARTUP``) of every notebook kernel the tests run (conftest.py).

1. jsonschema, imported with nbformat and otter in every grading kernel, builds the IRI grammar of
   the optional rfc3987_syntax package when it is installed: about 4 s per kernel, for a format
   check nothing here uses. The tests' kernels leave that checker out (jsonschema skips a format
   whose package is missing).
2. The course's figure rules (sma_lab.viz.kernel_startup): a cell fails on an unlabelled axis.
"""

import sys as _sys
from pathlib import Path as _Path

_sys.modules.setdefault("rfc3987_syntax", None)
_startup = _Path(__file__).resolve().parents[1] / "sma_lab" / "viz" / "kernel_startup.py"
exec(compile(_startup.read_text(encoding="utf-8"), str(_startup), "exec"))
