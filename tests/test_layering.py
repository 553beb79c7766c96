"""Lower layers never import higher ones (io must not pull in matplotlib or exudyn)."""

from __future__ import annotations

import subprocess
import sys


def test_io_imports_stay_light():
    code = ("import sys, mobilebody.io, mobilebody.trial; "
            "print(','.join(m for m in ('matplotlib', 'exudyn', 'cv2', 'filterpy') if m in sys.modules))")
    result = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert result.stdout.strip() == ""
