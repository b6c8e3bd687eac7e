"""One BLAS thread for small dense work: the one place that decides it.

The matrices of a servo loop are small (tens of states): a BLAS thread pool
only adds synchronisation, and on a loaded machine its threads wait for each
other's cores.  Measured on the 2-core machine at load 4: building 300 drawn
drives' loops (two ``expm`` each) took 7.6 s with OpenBLAS's default pool and
0.76 s with one thread; a 1..1000-track seek table 20 s against 10 s.
"""

from __future__ import annotations

__all__ = ["one_blas_thread"]

from typing import Any


def one_blas_thread() -> Any:
    """A context manager that holds BLAS to one thread inside it (threadpoolctl).

    Examples
    --------
    >>> import numpy as np
    >>> with one_blas_thread():
    ...     float(np.ones((3, 3)) @ np.ones(3) @ np.ones(3))
    9.0
    """
    from threadpoolctl import threadpool_limits

    return threadpool_limits(limits=1, user_api="blas")
