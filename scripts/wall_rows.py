#!/usr/bin/env python3
"""The stick wall's rows of the SPH viscous operator on a lattice, reduced to one dimension:
steady body-force Poiseuille flow between stick walls at N particles across, with the
operator's three forms of the wall (README, "Implicit step", the stick continuation).

The velocity gradient is the corrected SPH gradient of the cubic lattice (Wendland C2,
h = 1.3 dx), which on a lattice is a central difference over the neighbouring planes; the stick
wall's mirror ghosts carry v_g = -v_s, with the first layer's quadratic term (lagged in the
implicit step, which at steady state is the same).

  adjoint:    the force -G^T V tau of the fluid's energy alone (the implicit step without the
              continuation): the ghosts carry the stress at zero order
  continued:  the pair form with the ghosts' stress continued linearly from the source's
              one-sided gradient (the explicit step; the implicit step with the continuation)

Prints the steady first layers' velocity over the series solution g y (H - y) / (2 nu) for each,
with hourglass control (c_hg = 0.1) as the steps use it, and the spectral radius of the
continuation alone lagged behind the adjoint rows over a step of dt (in dx^2/nu): the iteration
(M/dt + A) v1 = M/dt v0 + b + (A - A_c) v0 (A_c the continued rows with the plain mirror, as A
leaves the lagged quadratic term out too), which would keep CG's symmetric operator, is stable
where it is below 1.

usage: scripts/wall_rows.py   (numpy; scripts/check_python.sh installs it into .venv)
"""
import numpy as np

H_OVER_DX = 1.3
C_HG = 0.1


def plane_sums():
    """The lattice's gradient weights per plane offset m (linear fields exact) and the
    hourglass pair weights -2 (dW/dr)/r summed over each plane (unit spacing, unit volume)."""
    h = H_OVER_DX

    def f(r):  # (dW/dr)/r of Wendland C2
        q = r / h
        return -105 / (16 * np.pi * h**5) * (1 - 0.5 * q) ** 3 if q < 2 else 0.0

    grad, hg = {}, {}
    for m in range(-3, 4):
        s = w = 0.0
        for a in range(-3, 4):
            for b in range(-3, 4):
                r = np.sqrt(a * a + b * b + m * m)
                if r > 0:
                    s += f(r) * m
                    w += -2 * f(r)
        if s != 0:
            grad[m], hg[m] = s, w
    norm = sum(grad[m] * m for m in grad)
    return {m: g / norm for m, g in grad.items()}, hg


C, W = plane_sums()


def operators(n):
    """The adjoint (symmetric) and continued operators for n layers, as matrices A with
    A u = force balance per unit volume (nu = 1, dx = 1): the steady state is A u = g."""
    eye = np.eye(n)

    def src(j):
        return 1 - j if j < 1 else (2 * n + 1 - j if j > n else j)

    def grad_plain(i):
        """Row of L_i with the plain mirror (no quadratic term)."""
        row = np.zeros(n)
        for m, c in C.items():
            j = i + m
            vj = eye[j - 1] if 1 <= j <= n else -eye[src(j) - 1]
            row += c * (vj - eye[i - 1])
        return row

    def value(j, quadratic):
        """Row of the velocity at lattice index j (a ghost: the mirror, with the first layer's
        quadratic term 2(d L_s n - u_s) when asked)."""
        if 1 <= j <= n:
            return eye[j - 1]
        s = src(j)
        row = -eye[s - 1]
        if quadratic and s in (1, n):
            sign = 1.0 if j < 1 else -1.0
            row = row + 2 * (0.5 * sign * grad_plain(s) - eye[s - 1])
        return row

    def grad(i, quadratic):
        if i < 1 or i > n:
            return grad(src(i), quadratic)
        return sum(c * (value(i + m, quadratic) - value(i, quadratic)) for m, c in C.items())

    # Hourglass control's energy over the fluid pairs (both operators carry it).
    rows, weights = [], []
    for i in range(1, n + 1):
        for m, c in C.items():
            j = i + m
            if 1 <= j <= n:
                rows.append(value(j, False) - value(i, False) - 0.5 * (grad(i, False) + grad(j, False)) * m)
                weights.append(0.25 * C_HG * W[m])
    jr, wr = np.array(rows), np.array(weights)
    hourglass = jr.T @ (wr[:, None] * jr)
    # Adjoint: the energy 1/2 sum_i L_i^2 (the quadratic term lagged: not in the operator).
    gl = np.array([grad(i, False) for i in range(1, n + 1)])
    adjoint = gl.T @ gl + hourglass
    def continued(quadratic):
        # tau_g = tau_s + (d tau/dy)_s (y_g - y_s), the one-sided corrected gradient.
        tau = np.array([grad(i, quadratic) for i in range(1, n + 1)])

        def one_sided(i):
            num, den = np.zeros(n), 0.0
            for m, c in C.items():
                if 1 <= i + m <= n:
                    num += c * (tau[i + m - 1] - tau[i - 1])
                    den += c * m
            return num / den

        def tau_at(j):
            if 1 <= j <= n:
                return tau[j - 1]
            s = src(j)
            return tau[s - 1] + one_sided(s) * (j - s)

        force = [sum(c * (tau_at(i + m) + tau_at(i)) for m, c in C.items()) for i in range(1, n + 1)]
        return -np.array(force) + hourglass

    # The steady state with the quadratic term (at steady state its lag is exact), and the
    # continuation alone (plain mirror) for the lagged iteration, as the adjoint's operator
    # leaves the quadratic term out too.
    return adjoint, continued(True), continued(False), gl


def steady_adjoint(n, adjoint, gl, steps=400):
    """The adjoint form's steady state with the quadratic term lagged (fixed point)."""
    u = np.zeros(n)
    eye = np.eye(n)
    for _ in range(steps):
        # The lagged quadratic term's constant in the first layers' ghosts, and its force.
        qb = 2 * (0.5 * gl[0] @ u - u[0])
        qt = 2 * (-0.5 * gl[-1] @ u - u[-1])
        lq = np.zeros(n)
        for i in range(1, n + 1):
            for m, c in C.items():
                j = i + m
                if j == 0:
                    lq[i - 1] += c * qb
                elif j == n + 1:
                    lq[i - 1] += c * qt
        u_next = np.linalg.lstsq(adjoint, np.ones(n) - gl.T @ lq, rcond=None)[0]
        if np.allclose(u_next, u, rtol=0, atol=1e-14):
            break
        u = u_next
    return u


def main():
    print(f"Wendland C2, h = {H_OVER_DX} dx, hourglass c_hg = {C_HG}; layers' velocity / series")
    for n in (4, 8, 20):
        adjoint, continued, continued_plain, gl = operators(n)
        y = np.arange(1, n + 1) - 0.5
        series = y * (n - y) / 2
        ua = steady_adjoint(n, adjoint, gl) / series
        uc = np.linalg.solve(continued, np.ones(n)) / series
        k = min(n // 2, 4)
        print(f"  {n:2d} across: adjoint   {np.round(ua[:k], 4)}")
        print(f"             continued {np.round(uc[:k], 4)}")
        radii = []
        for dt in (0.1, 1.0, 10.0, 100.0, 1e4):
            g = np.linalg.solve(np.eye(n) / dt + adjoint, np.eye(n) / dt + adjoint - continued_plain)
            radii.append(max(abs(np.linalg.eigvals(g))))
        print("             continued rows lagged, spectral radius at dt = 0.1, 1, 10, 100, 1e4 dx^2/nu:",
              " ".join(f"{r:.3f}" for r in radii))


if __name__ == "__main__":
    main()
