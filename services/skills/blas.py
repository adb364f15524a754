"""How many BLAS threads the skill engine's factorisations use (default 1).

Measured on the 2-core machine this runs on: a 1500×1500 Cholesky takes 42 ms on one
OpenBLAS thread whether the machine is idle or busy, while two threads on two cores that
other processes also use take 70 ms typically and up to 1.7 s when a thread is
descheduled (the threads spin-wait for each other). One thread is as fast when idle and
far more predictable when not, so training runs inside :func:`limited_blas`.
``SKILLWEAVE_BLAS_THREADS`` overrides the number (0 = leave the library's default).
"""

from __future__ import annotations

import contextlib
from collections.abc import Iterator
from typing import Any

from shared.config import env_int

_controller: Any = None


def _threads() -> int:
    try:
        return env_int("SKILLWEAVE_BLAS_THREADS")
    except ValueError:  # ConfigError is one
        return 1


@contextlib.contextmanager
def limited_blas() -> Iterator[None]:
    """Limit BLAS threads for the duration of a block (a no-op without threadpoolctl)."""
    global _controller
    n = _threads()
    if n <= 0:
        yield
        return
    if _controller is None:
        try:
            import scipy.linalg  # noqa: F401  (load scipy's BLAS before the controller looks)
            from threadpoolctl import ThreadpoolController
        except ImportError:
            _controller = False
        else:
            _controller = ThreadpoolController()
    if _controller is False:
        yield
        return
    with _controller.limit(limits=n, user_api="blas"):
        yield
