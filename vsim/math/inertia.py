"""Principal inertias of a rigid body, as MuJoCo takes them (each at most the sum of the other two)."""
from __future__ import annotations

import numpy as np

#: A largest principal inertia this far (relative to their sum) beyond the sum of the other two is a rigid body's
#: rounded: a thin plate's Iz = Ix + Iy lands there in floating point (2.7e-20 over for m b^2 / 12, m a^2 / 12,
#: m (a^2 + b^2) / 12). The scenario's check (vsim.run.scenario) is this one.
INERTIA_ROUNDING = 1e-12


def rigid_inertia(inertia) -> list[float]:
    """Principal inertias as MuJoCo takes them, each at most the sum of the other two exactly (MuJoCo refuses any
    excess): a largest one over that sum by rounding (INERTIA_ROUNDING) is the sum; ValueError where it is more."""
    inertia = [float(value) for value in inertia]
    largest = int(np.argmax(inertia))
    others = [value for axis, value in enumerate(inertia) if axis != largest]
    excess = inertia[largest] - (others[0] + others[1])
    if excess > INERTIA_ROUNDING * sum(inertia):
        raise ValueError(f"principal inertias {inertia} are not a rigid body's: each must be at most the sum of the other two")
    inertia[largest] = min(inertia[largest], others[0] + others[1])
    return inertia
