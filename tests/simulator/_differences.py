"""Central-difference Jacobians of a MechanicalSystem's force, for tests of analytic ones."""

import numpy as np


def force_differences(system, t, q, v, *, h=1e-7):
    """``(dQ/dq, dQ/dv)`` of ``system.force`` by central differences with step `h`.

    Returns two dense ``(n, n)`` arrays; the truncation error is O(h^2), the
    round-off about ``eps |Q| / h``.
    """
    n = system.n
    out = []
    for which in ("q", "v"):
        fd = np.zeros((n, n))
        for j in range(n):
            d = np.zeros(n)
            d[j] = h
            if which == "q":
                fd[:, j] = (system.force(t, q + d, v) - system.force(t, q - d, v)) / (2 * h)
            else:
                fd[:, j] = (system.force(t, q, v + d) - system.force(t, q, v - d)) / (2 * h)
        out.append(fd)
    return tuple(out)
