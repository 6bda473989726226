"""Batched P3P in NumPy: the camera poses that map three world points onto three viewing rays, for
many triples at once.

RANSAC with a 10 px threshold on dense correspondences at 20 % inliers solves hundreds of minimal
problems per hypothesis, so the solver is closed-form element-wise arithmetic over the batch (no
per-sample Python loop, no per-sample LAPACK call), arrays laid out components first ((3, m)).

Formulation: with unit rays ``y_i`` and unknown depths ``l_i``, the camera points ``l_i y_i`` must
keep the world triangle's squared side lengths ``a_ij``::

    l_i^2 + l_j^2 - 2 b_ij l_i l_j = a_ij,      b_ij = y_i . y_j

The combinations ``D1 = a23 (12) - a12 (23)`` and ``D2 = a23 (13) - a13 (23)`` are homogeneous
conics in depth space through every solution. A real root of the cubic ``det(w1 D1 + w2 D2) = 0``
gives a degenerate member ``D0`` of their pencil: two lines through its null vector ``n``. Restricted
to the plane orthogonal to ``n``, ``D0`` is a 2x2 form whose two isotropic directions ``q`` span the
lines with ``n``; each line ``a n + b q`` meets ``D1`` (or ``D2``) in at most two points, a quadratic
in ``a / b``. The side lengths fix each point's scale: up to four depth triples. The pose follows
from the world triangle and its camera image (``R = Y X^-1``, made orthonormal). The pencil of conics
is the idea of Persson and Nordberg's Lambda Twist (ECCV 2018); this is an independent formulation.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

MAX_SOLUTIONS = 4
#: Newton steps on the depths by ``p3p_depths(polish=True)``: the closed form is within ~1e-9
#: (relative), one step reaches ~1e-14.
GAUSS_NEWTON_STEPS = 1


def dot3(a, b) -> np.ndarray:
    """Dot products of 3-vectors stored components first (a[0], a[1], a[2] are arrays)."""
    return a[0] * b[0] + a[1] * b[1] + a[2] * b[2]


def cross3(a, b) -> np.ndarray:
    """Cross products of 3-vectors stored components first, as a (3, ...) array."""
    return np.stack([a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]])


def _sym_times(S, x) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """S x for a symmetric matrix given by its entries (00, 01, 02, 11, 12, 22)."""
    p, q, r, s, u, v = S
    return p * x[0] + q * x[1] + r * x[2], q * x[0] + s * x[1] + u * x[2], r * x[0] + u * x[1] + v * x[2]


def _cubic_root(c3: np.ndarray, c2: np.ndarray, c1: np.ndarray, c0: np.ndarray) -> np.ndarray:
    """A real root of c3 x^3 + c2 x^2 + c1 x + c0 (c3 != 0), the best-conditioned one, plus a Newton step.

    Of three real roots the middle one never has the steepest slope; the extreme root farther from
    it does, which is the smallest when R >= 0 (trigonometric form) and the largest when R < 0. With
    one real root, Cardano's formula in its cancellation-free form; both branches carry -sign(R).
    """
    inv = 1.0 / c3
    B, C, D = c2 * inv, c1 * inv, c0 * inv
    B3 = B * (1.0 / 3.0)
    Q = B3 * B3 - C * (1.0 / 3.0)
    R = B3 * B3 * B3 - 0.5 * B3 * C + 0.5 * D
    Q3 = Q * Q * Q
    R2 = R * R
    absR = np.abs(R)
    three = R2 < Q3
    sq = np.sqrt(np.maximum(Q, 0.0))
    trig = 2.0 * sq * np.cos(np.arccos(np.minimum(absR / np.where(three, sq * Q, 1.0), 1.0)) * (1.0 / 3.0))
    A = np.cbrt(absR + np.sqrt(np.maximum(R2 - Q3, 0.0)))
    cardano = A + Q / A
    x = np.copysign(np.where(three, trig, cardano), -R) - B3
    f = ((x + B) * x + C) * x + D
    df = (3.0 * x + 2.0 * B) * x + C
    step = f / df
    return np.where(np.isfinite(step), x - step, x)


def p3p_invariants(rays, world) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """(a12, a13, a23, b12, b13, b23): squared world side lengths and ray cosines of triples given as
    three (3, m) ray arrays and three (3, m) world point arrays (components first)."""
    y1, y2, y3 = rays
    x1, x2, x3 = world
    d12, d13, d23 = x1 - x2, x1 - x3, x2 - x3
    return (dot3(d12, d12), dot3(d13, d13), dot3(d23, d23), dot3(y1, y2), dot3(y1, y3), dot3(y2, y3))


def p3p_depths(a12: np.ndarray, a13: np.ndarray, a23: np.ndarray, b12: np.ndarray, b13: np.ndarray,
               b23: np.ndarray, polish: bool = True) -> tuple[np.ndarray, np.ndarray]:
    """Depths of the three points along their rays, for every solution of every triple.

    Inputs (m,): squared side lengths ``a_ij`` and ray cosines ``b_ij`` (``p3p_invariants``). Returns
    ``depths`` (3, 4, m) (point, solution, triple) and ``valid`` (4, m): solution k of triple j is valid
    when it is real with three positive depths (NaN where not real). Degenerate triples (coincident or
    collinear points, parallel rays) have no valid solution. ``polish`` adds ``GAUSS_NEWTON_STEPS``
    Newton steps; without them the depths are good to ~1e-9 (relative), plenty to test a pixel
    threshold.
    """
    m = a12.shape[-1]
    with np.errstate(all="ignore"):
        # D1 = [[p1, q1, 0], [q1, s1, u1], [0, u1, v1]], D2 = [[p1, 0, r2], [0, s2, u2], [r2, u2, v2]]
        p1, q1, s1, u1, v1 = a23, -a23 * b12, a23 - a12, a12 * b23, -a12
        r2, s2, u2, v2 = -a23 * b13, -a13, a13 * b23, a23 - a13
        # det(w1 D1 + w2 D2) = c0 w1^3 + c1 w1^2 w2 + c2 w1 w2^2 + c3 w2^3 (adjugates and traces)
        A00, A22 = s1 * v1 - u1 * u1, p1 * s1 - q1 * q1
        B00, B11 = s2 * v2 - u2 * u2, p1 * v2 - r2 * r2
        c0 = p1 * A00 - q1 * q1 * v1
        c3 = p1 * B00 - r2 * r2 * s2
        c1 = A00 * p1 + p1 * v1 * s2 + A22 * v2 + 2.0 * (q1 * u1 * r2 - p1 * u1 * u2)
        c2 = B00 * p1 + B11 * s1 + p1 * s2 * v1 + 2.0 * (r2 * u2 * q1 - p1 * u2 * u1)
        # solve for the ratio whose cubic has the larger leading coefficient
        by_d2 = np.abs(c3) >= np.abs(c0)
        g = _cubic_root(np.where(by_d2, c3, c0), np.where(by_d2, c2, c1), np.where(by_d2, c1, c2),
                        np.where(by_d2, c0, c3))
        w1, w2 = np.where(by_d2, 1.0, g), np.where(by_d2, g, 1.0)
        D0 = (p1 * (w1 + w2), w1 * q1, w2 * r2, w1 * s1 + w2 * s2, w1 * u1 + w2 * u2, w1 * v1 + w2 * v2)
        # its null vector: the adjugate of a rank-2 symmetric matrix is a multiple of n n^T; take
        # the column with the largest diagonal entry
        P, Qe, Re, S, U, V = D0
        adj = (S * V - U * U, Re * U - Qe * V, Qe * U - Re * S, P * V - Re * Re, Qe * Re - P * U, P * S - Qe * Qe)
        d0, d1, d2 = np.abs(adj[0]), np.abs(adj[3]), np.abs(adj[5])
        first, second = (d0 >= d1) & (d0 >= d2), d1 > d2
        n: Sequence[np.ndarray] = [np.where(first, adj[0], np.where(second, adj[1], adj[2])),
             np.where(first, adj[1], np.where(second, adj[3], adj[4])),
             np.where(first, adj[2], np.where(second, adj[4], adj[5]))]
        # orient n into z >= 0 and normalise: then an orthonormal basis (e, f) of its plane is
        # the Householder-like pair below, stable for every unit n with n_z >= 0
        k = np.copysign(1.0 / np.sqrt(dot3(n, n)), n[2])
        nx, ny, nz = n[0] * k, n[1] * k, n[2] * k
        h = 1.0 / (1.0 + nz)
        nxh = nx * h
        e = (1.0 - nx * nxh, -ny * nxh, -nx)
        f = (-ny * nxh, 1.0 - ny * ny * h, -ny)
        # D0 on that plane: [[al, be], [be, ga]]; its isotropic directions span the two lines
        D0e = _sym_times(D0, e)
        al, be, ga = dot3(e, D0e), dot3(f, D0e), dot3(f, _sym_times(D0, f))
        t = -(be + np.copysign(np.sqrt(np.maximum(be * be - al * ga, 0.0)), be))  # touching lines: one double line
        lines = [tuple(t * ei + al * fi for ei, fi in zip(e, f, strict=True)),
                 tuple(ga * ei + t * fi for ei, fi in zip(e, f, strict=True))]
        # meet each line a n + b q with the member of D1, D2 that contributes less to D0 (the other
        # is nearly D0 itself, whose whole line would count as a solution)
        use_d2 = np.abs(w1) * (a12 + a23) >= np.abs(w2) * (a13 + a23)
        z = np.zeros_like(a12)
        conic = (p1, np.where(use_d2, z, q1), np.where(use_d2, r2, z), np.where(use_d2, s2, s1),
                 np.where(use_d2, u2, u1), np.where(use_d2, v2, v1))
        n = (nx, ny, nz)
        Cn = _sym_times(conic, n)
        Cnn = dot3(n, Cn)
        depths = np.empty((3, MAX_SOLUTIONS, m))
        for li, q in enumerate(lines):
            Cnq, Cqq = dot3(q, Cn), dot3(q, _sym_times(conic, q))
            r = -(Cnq + np.copysign(np.sqrt(Cnq * Cnq - Cnn * Cqq), Cnq))  # NaN where complex
            for ri, (a, b) in enumerate(((r, Cnn), (Cqq, r))):
                for i in range(3):
                    depths[i, 2 * li + ri] = a * n[i] + b * q[i]
        # scale by the side lengths (sum of the three equations); sign: valid depths are positive
        l1, l2, l3 = depths
        F = (l1 * l1 + l2 * l2 + l3 * l3) * 2.0 - 2.0 * (b12 * (l1 * l2) + b13 * (l1 * l3) + b23 * (l2 * l3))
        depths *= np.copysign(np.sqrt((a12 + a13 + a23) / F), l1 + l2 + l3)
        if polish:
            for _ in range(GAUSS_NEWTON_STEPS):
                depths = gauss_newton_step(depths, a12, a13, a23, b12, b13, b23)
        valid = (depths[0] > 0) & (depths[1] > 0) & (depths[2] > 0) & np.isfinite(depths).all(0)
    return depths, valid


def gauss_newton_step(depths: np.ndarray, a12, a13, a23, b12, b13, b23) -> np.ndarray:
    """One Newton step of depths (3, ...) on the three side-length equations (3x3 system, Cramer's rule);
    entries whose system is singular are left as they are."""
    l1, l2, l3 = depths
    with np.errstate(all="ignore"):
        r12 = l1 * l1 + l2 * l2 - 2 * b12 * l1 * l2 - a12
        r13 = l1 * l1 + l3 * l3 - 2 * b13 * l1 * l3 - a13
        r23 = l2 * l2 + l3 * l3 - 2 * b23 * l2 * l3 - a23
        # Jacobian rows: d r12 = (j11, j12, 0), d r13 = (j21, 0, j23), d r23 = (0, j32, j33)
        j11, j12 = 2 * (l1 - b12 * l2), 2 * (l2 - b12 * l1)
        j21, j23 = 2 * (l1 - b13 * l3), 2 * (l3 - b13 * l1)
        j32, j33 = 2 * (l2 - b23 * l3), 2 * (l3 - b23 * l2)
        inv = -1.0 / (j11 * j23 * j32 + j12 * j21 * j33)
        d1 = (r12 * (-j23 * j32) - j12 * (r13 * j33 - j23 * r23)) * inv
        d2 = (j11 * (r13 * j33 - j23 * r23) - r12 * (j21 * j33)) * inv
        d3 = (r12 * (j21 * j32) - j11 * (j32 * r13) - j12 * (j21 * r23)) * inv
        step = np.stack([d1, d2, d3])
        return np.where(np.isfinite(step).all(0), depths - step, depths)


def triangle_frame_inverse(world: Sequence[np.ndarray]) -> np.ndarray:
    """Rows (3, 3, m) of the inverse of X = [x2 - x1, x3 - x1, n], n = (x2 - x1) x (x3 - x1): they map
    a world offset from x1 to its coordinates in the triangle's frame. With det X = |n|^2 the rows
    are (d3 x n, n x d2, n) / |n|^2 (NaN where the triangle is degenerate)."""
    x1, x2, x3 = world
    d2, d3 = x2 - x1, x3 - x1
    n = cross3(d2, d3)
    with np.errstate(all="ignore"):
        inv = 1.0 / dot3(n, n)
    return np.stack([cross3(d3, n) * inv, cross3(n, d2) * inv, n * inv])


def nearest_rotation(M: np.ndarray) -> np.ndarray:
    """The rotations closest to (..., 3, 3) matrices (polar factor, determinant +1)."""
    U, _, Vt = np.linalg.svd(M)
    d = np.sign(np.linalg.det(U @ Vt))
    U[..., :, 2] *= d[..., None]
    return U @ Vt


def poses_from_depths(depths: np.ndarray, rays: Sequence[np.ndarray],
                      world: Sequence[np.ndarray]) -> tuple[np.ndarray, np.ndarray]:
    """World-to-camera poses of depth solutions: ``depths`` (3, ...) broadcasting against the (3, m)
    ray and world arrays -> R (..., 3, 3) (the rotation nearest to ``Y X^-1``), t (..., 3)."""
    lead = (1,) * (depths.ndim - 2)  # the solution axes between xyz and the triple axis
    c1, c2, c3 = (depths[i] * rays[i].reshape(3, *lead, -1) for i in range(3))
    u, v = c2 - c1, c3 - c1
    Xinv = triangle_frame_inverse(world).reshape(3, 3, *lead, -1)  # (row, xyz, ..., m)
    Y = np.stack([u, v, cross3(u, v)])  # (column, xyz, ..., m)
    M = np.einsum("kc...,kd...->...cd", Y, np.broadcast_to(Xinv, (3, 3, *Y.shape[2:])))
    with np.errstate(all="ignore"):
        ok = np.isfinite(M).all((-1, -2))
        R = nearest_rotation(np.where(ok[..., None, None], M, np.eye(3)))
    R[~ok] = np.nan
    x1 = np.broadcast_to(world[0].reshape(3, *lead, -1), c1.shape)
    t = np.moveaxis(c1, 0, -1) - np.einsum("...ij,j...->...i", R, x1)
    return R, t


def rays_from_pixels(points2d: np.ndarray, K: np.ndarray) -> np.ndarray:
    """Unit viewing rays (..., 3) of pixels (..., 2) through a pinhole camera K."""
    h = np.concatenate([points2d, np.ones((*points2d.shape[:-1], 1))], -1) @ np.linalg.inv(K).T
    return h / np.linalg.norm(h, axis=-1, keepdims=True)


def solve_p3p(points2d: np.ndarray, points3d: np.ndarray, K: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """All P3P solutions of (n, 3, 2) pixels and (n, 3, 3) world points: world-to-camera rotations
    (n, 4, 3, 3), translations (n, 4, 3) and a validity mask (n, 4); invalid slots hold NaN or junk."""
    rays = rays_from_pixels(np.asarray(points2d, float), np.asarray(K, float))
    world = np.asarray(points3d, float)
    ray_cols = tuple(np.ascontiguousarray(rays[:, i].T) for i in range(3))
    world_cols = tuple(np.ascontiguousarray(world[:, i].T) for i in range(3))
    depths, valid = p3p_depths(*p3p_invariants(ray_cols, world_cols))
    with np.errstate(all="ignore"):
        R, t = poses_from_depths(np.where(valid, depths, 1.0), ray_cols, world_cols)
    valid &= np.isfinite(R).all((-1, -2)) & np.isfinite(t).all(-1)
    return R.swapaxes(0, 1), t.swapaxes(0, 1), valid.T
