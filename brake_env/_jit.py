"""The one compilation policy of every hot kernel.

``nogil`` lets batches run on threads; ``cache`` keeps compiled code across processes;
``error_model="numpy"`` makes a division by zero give inf/nan (which the integrator flags as an
unstable state) instead of raising inside compiled code.
"""

from numba import njit

kernel = njit(cache=True, nogil=True, error_model="numpy")
inline_kernel = njit(cache=True, nogil=True, error_model="numpy", inline="always")
