r"""SPH smoothing kernels.

Both kernels are radial, W(r, h) = \alpha_d w(q) with q = r/h, support radius 2h, and
normalised so that \int W dV = 1 in d dimensions.

Wendland C2 (the default; no pairing instability, smooth pressure)::

    w(q) = (1 - q/2)^4 (2q + 1),                 0 <= q < 2
    alpha_2 = 7 / (4 pi h^2),  alpha_3 = 21 / (16 pi h^3)

Cubic B-spline (Monaghan & Lattanzio 1985)::

    w(q) = 1 - 3/2 q^2 + 3/4 q^3     (0 <= q < 1)
           1/4 (2 - q)^3             (1 <= q < 2)
    alpha_2 = 10 / (7 pi h^2),  alpha_3 = 1 / (pi h^3)

The gradient is \nabla_i W_ij = (dW/dr) x_ij / r = F_ij x_ij with F = (dW/dr)/r <= 0; the
solver caches W_ij and F_ij per neighbour pair, and every SPH operator is written with F.
"""
import math

from fluid.jit import njit

WENDLAND = 0
CUBIC = 1
KERNELS = {"wendland": WENDLAND, "cubic": CUBIC}


@njit
def alpha(kind, h, dim):
    """Normalisation constant alpha_d of kernel ``kind``."""
    if kind == WENDLAND:
        if dim == 2:
            return 7.0 / (4.0 * math.pi * h * h)
        if dim == 3:
            return 21.0 / (16.0 * math.pi * h * h * h)
        return 3.0 / (4.0 * h)
    if dim == 2:
        return 10.0 / (7.0 * math.pi * h * h)
    if dim == 3:
        return 1.0 / (math.pi * h * h * h)
    return 2.0 / (3.0 * h)


@njit
def w_and_f(kind, r, h, a):
    """Kernel value W(r) and F(r) = (dW/dr)/r (finite at r = 0) for normalisation ``a``."""
    q = r / h
    if q >= 2.0:
        return 0.0, 0.0
    if kind == WENDLAND:
        t = 1.0 - 0.5 * q
        t3 = t * t * t
        w = a * t3 * t * (2.0 * q + 1.0)
        # dw/dq = -5 q (1 - q/2)^3 ;  F = (dw/dq) / (h q) * a / h ... = -5 a t^3 / h^2
        f = -5.0 * a * t3 / (h * h)
        return w, f
    if q < 1.0:
        w = a * (1.0 - 1.5 * q * q + 0.75 * q * q * q)
        f = a * (-3.0 + 2.25 * q) / (h * h)
    else:
        t = 2.0 - q
        w = a * 0.25 * t * t * t
        f = -a * 0.75 * t * t / (h * h * q) if q > 0.0 else 0.0
    return w, f
