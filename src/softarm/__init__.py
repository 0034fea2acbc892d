"""softarm: control stack of a spherical soft robotic arm.

The dense linear algebra of the learning certificate runs on small matrices where a
multi-threaded BLAS only contends with the simulation for the cores (measured 10x slower on a
2-core machine), so one BLAS thread is the default unless the user chose otherwise.
"""

import os as _os

for _var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    _os.environ.setdefault(_var, "1")

__version__ = "0.1.0"
