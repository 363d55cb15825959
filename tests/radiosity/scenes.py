"""Small generated scenes for the radiosity tests and benchmark (no files)."""

import numpy as np


def quad(origin, u, v, n=1):
    """(V, T): the parallelogram origin + [0,1]u + [0,1]v as an n x n grid of triangle pairs,
    its normal along u x v."""
    o, u, v = (np.asarray(x, dtype=np.float64) for x in (origin, u, v))
    s = np.linspace(0, 1, n + 1)
    V = (o + s[:, None, None] * u + s[None, :, None] * v).reshape(-1, 3)
    i, j = np.meshgrid(np.arange(n), np.arange(n), indexing="ij")
    a = (i * (n + 1) + j).ravel()
    b, c, d = a + (n + 1), a + (n + 1) + 1, a + 1
    return V, np.concatenate([np.stack([a, b, c], 1), np.stack([a, c, d], 1)])


def merge(parts):
    """One (V, T) of several, and the index of the part each triangle came from."""
    Vs, Ts, owner, base = [], [], [], 0
    for k, (V, T) in enumerate(parts):
        Vs.append(V)
        Ts.append(T + base)
        owner.append(np.full(len(T), k))
        base += len(V)
    return np.vstack(Vs), np.vstack(Ts), np.concatenate(owner)


def inward_box(n=2, size=1.0):
    """The six walls of the cube [0, size]^3 facing inwards (floor, ceiling, -x, +x, -y, +y)."""
    s = float(size)
    e = np.eye(3) * s
    walls = [quad((0, 0, 0), e[0], e[1], n),        # floor z = 0, normal +z
             quad((0, 0, s), e[1], e[0], n),        # ceiling, normal -z
             quad((0, 0, 0), e[1], e[2], n),        # x = 0, normal +x
             quad((s, 0, 0), e[2], e[1], n),        # x = s, normal -x
             quad((0, 0, 0), e[2], e[0], n),        # y = 0, normal +y
             quad((0, s, 0), e[0], e[2], n)]        # y = s, normal -y
    return merge(walls)
