"""The interface every admittance law implements (see :mod:`powersteer.core.laws`)."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

__all__ = ["AdmittanceLaw"]


def _six(x: Sequence[float] | np.ndarray, name: str) -> list[float]:
    """Six plain floats from a numpy array or a sequence, or a ValueError naming the problem."""
    try:
        v = x.tolist() if isinstance(x, np.ndarray) else [float(e) for e in x]
    except (TypeError, ValueError):
        raise ValueError(f"{name}: expected 6 numbers [Fx, Fy, Fz, Tx, Ty, Tz], got {x!r}") from None
    if len(v) != 6:
        raise ValueError(f"{name}: expected 6 numbers [Fx, Fy, Fz, Tx, Ty, Tz], got {len(v)} ({x!r})")
    return v


class AdmittanceLaw:
    """Common interface: ``law(wrench_base, dt) -> twist_base`` and ``reset()``."""

    #: whether torques produce angular velocity
    angular_enabled: bool

    def __call__(self, wrench_base: Sequence[float] | np.ndarray, dt: float) -> np.ndarray:
        return np.array(self.twist_list(_six(wrench_base, "wrench_base"), dt))

    def twist_list(self, w: list[float], dt: float) -> list[float]:
        """The law on six plain floats (the controller's hot path; no validation of ``w``)."""
        raise NotImplementedError

    def reset(self) -> None:
        """Forget internal state (no-op for stateless laws)."""
