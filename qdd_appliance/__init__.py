"""qdd-appliance: control appliance for a compliant QDD ultrasound end-effector."""

import os as _os

# One BLAS thread. The estimator's matrices are small (8x8 to 11x11); with a
# multi-threaded OpenBLAS, scipy's expm on them takes ~8 ms instead of ~17 us (thread
# wake-ups), and the first ticks of a real-time run overran by 30-125 ms, enough to
# trip the status-timeout and deadline interlocks. This must run before numpy is
# imported, which is why it lives here; an explicit setting in the environment wins.
for _var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    _os.environ.setdefault(_var, "1")

__version__ = "0.1.0"
