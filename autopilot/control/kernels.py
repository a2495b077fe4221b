"""The compiled-kernel interface: what code outside ``autopilot`` may use of the compiled
controllers (OURS: plumbing, no math).

A simulation harness (``sitl_plant``) compiles its own kernels with ``jit`` (numba, with this
project's safe disk cache) and may run a controller's compiled update inside its own compiled
loop through ``Controller.compiled_loop()``'s ``LoopSpec``: these names are the layout of the
flat vectors that update reads, its status codes and its step rule. Everything else in
``autopilot.control`` prefixed ``_`` is the controllers' own and may change without notice.
"""

from ._compiled import (N_REF, N_X, R_ACC, R_EUL, R_EUL_ACC, R_EUL_RATE, R_POS, R_VEL,
                        STATUS_OK, X_EUL, X_FLAP, X_POS, Kernels, LoopSpec, all_finite,
                        clipped_dt, pack_reference, pack_state)
from ._jit_cache import jit

__all__ = ["N_REF", "N_X", "R_ACC", "R_EUL", "R_EUL_ACC", "R_EUL_RATE", "R_POS", "R_VEL",
           "STATUS_OK", "X_EUL", "X_FLAP", "X_POS", "Kernels", "LoopSpec", "all_finite",
           "clipped_dt", "jit", "pack_reference", "pack_state"]
