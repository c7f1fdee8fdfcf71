# Types of the C extension _kernels.c (the step of `ppo`).
import numpy as np
from numpy.typing import NDArray

class TanhActor:
    def __init__(
        self,
        w0: NDArray[np.float64],
        w1: NDArray[np.float64],
        w2: NDArray[np.float64],
        err_a: NDArray[np.float64] | None = None,
        err_b: NDArray[np.float64] | None = None,
    ) -> None: ...
    @property
    def n_in(self) -> int: ...
    @property
    def error_state(self) -> tuple[float, ...]: ...
    def error_step(self, e_f: float, e_omega: float) -> None: ...
    def error_reset(self) -> None: ...
    def mean(
        self,
        head: tuple[float, ...],
        src: NDArray[np.float64] | None,
        idx: NDArray[np.int64] | None,
    ) -> tuple[float, float]: ...

def sway_can_stop(
    y: float, v: float, a: float, da: float, y_limit: float, da_max: float, dt: float
) -> bool: ...
def sway_largest_safe(
    y: float, v: float, a: float, da: float, y_limit: float, da_max: float, dt: float
) -> float: ...
