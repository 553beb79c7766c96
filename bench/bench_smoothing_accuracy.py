"""Issue 29's table: acceleration error of the default smoother (acceleration-risk bandwidth) beside the
truth-chosen Butterworth cut-off, Winter's residual cut-off, a GCV cubic spline and the likelihood bandwidth,
on the synthetic lab's markers (0.5 and 1 mm noise, 5 subjects), three gait harmonics and a sway with an
impact; the ±1σ coverage of the stated acceleration σ; and the speed (60 markers × 3000 frames, tuning
included).

``python bench/bench_smoothing_accuracy.py [first_seed [last_seed]]`` (default 100-110: seeds used for no
choice; the rule was chosen on harmonic seeds 0-9 and lab subjects 0-4).  About 5 minutes, most of it the GCV
spline (SciPy fits one series at a time).
"""

from __future__ import annotations

import os
import sys

os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

from mobilebody.validation.smoothing_accuracy import main  # noqa: E402

if __name__ == "__main__":
    main(sys.argv[1:] if len(sys.argv) > 1 and sys.argv[1].isdigit() else [])
