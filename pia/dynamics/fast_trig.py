"""Fast layer: float64 sin, cos and arctan as plain jnp arithmetic, for the ODE's JAX path.

XLA on the CPU evaluates jnp.sin, jnp.cos, jnp.arctan and jnp.arctan2 one element at a
time (~20-40 ns each, float32 no faster), while a multiply-add runs vectorised at under
1 ns. One ODE period evaluates ~80 of them per car (8 RK4 stages x 4 tyre arctans, 2 slip
arctan2s, 2 Magic Formula sines, the heading's sin and cos), most of its time at batch
4096 (reference/benchmarks.md). The same functions written as range reduction + a Taylor
polynomial (Horner, exact rational coefficients) are fused and vectorised by XLA with the
rest of the derivative.

Accuracy (tests/test_fast_trig.py, against NumPy's libm for |x| from 1e-3 to ~5e6): sin
and cos within 4 ulp of 1 absolute (8.9e-16; measured 2.2e-16), arctan within 4 ulp
relative (measured 2); NaN in NaN out, sin and cos of +-inf NaN, arctan(+-inf) = +-pi/2.
Differentiable: the reductions are piecewise constant shifts, so jax.grad gives the
polynomials' derivatives (cos, sin and 1 / (1 + x^2) to the same rounding), including at 0.
Valid for |x| < 2^22 pi/2 (the three-part pi/2 below is exact times any such quadrant
count); the ODE's heading stays far inside (one lap adds 2 pi).
"""

from __future__ import annotations

import math
from decimal import Decimal, localcontext

import jax.numpy as jnp

_ATAN_TERMS = 20
"""Taylor terms of arctan(t) / t = sum_k (-1)^k t^2k / (2k + 1) on |t| <= tan(pi/8): the
first left out is below 0.1716^20 / 41 < 1e-17 relative."""
_SIN_TERMS = 10
"""Taylor terms of sin(r) / r and cos(r) on |r| <= pi/4: the first left out is below
(pi/4)^20 / 20! < 1e-20."""
_TAN_PI_8 = math.sqrt(2.0) - 1.0

_ATAN_C = tuple((-1) ** k / (2 * k + 1) for k in range(_ATAN_TERMS))
_SIN_C = tuple((-1) ** k / math.factorial(2 * k + 1) for k in range(_SIN_TERMS))
_COS_C = tuple((-1) ** k / math.factorial(2 * k) for k in range(_SIN_TERMS))


def _split_half_pi() -> tuple[float, float, float]:
    """pi/2 = P1 + P2 + P3 (Cody-Waite), P1 and P2 with 30 significant bits, so k * P1 and
    k * P2 are exact floats for |k| < 2^22 and x - k pi/2 loses nothing to cancellation."""
    pi = Decimal("3.14159265358979323846264338327950288419716939937510582097494459")
    parts = []
    with localcontext() as ctx:
        ctx.prec = 60
        rest = pi / 2
        for _ in range(2):
            mantissa, exponent = math.frexp(float(rest))
            head = math.ldexp(math.floor(mantissa * 2**30), exponent - 30)
            parts.append(head)
            rest -= Decimal(head)
        parts.append(float(rest))
    return parts[0], parts[1], parts[2]


_P1, _P2, _P3 = _split_half_pi()


def _horner(z, coeffs):
    p = coeffs[-1]
    for c in coeffs[-2::-1]:
        p = p * z + c
    return p


def sin_cos(x):
    """(sin x, cos x), float64: x = k pi/2 + r with |r| <= pi/4, Taylor in r, quadrant k mod 4."""
    k = jnp.rint(x * (2.0 / math.pi))
    r = ((x - k * _P1) - k * _P2) - k * _P3
    z = r * r
    s, c = r * _horner(z, _SIN_C), _horner(z, _COS_C)
    q = k - 4.0 * jnp.floor(k * 0.25)  # k mod 4: 0, 1, 2, 3 (exact; jnp.mod is a libm call)
    odd = (q == 1.0) | (q == 3.0)
    sin = jnp.where(q < 2.0, 1.0, -1.0) * jnp.where(odd, c, s)
    cos = jnp.where((q == 0.0) | (q == 3.0), 1.0, -1.0) * jnp.where(odd, s, c)
    return sin, cos


def sin(x):
    """sin x, float64 (`sin_cos`)."""
    return sin_cos(x)[0]


def arctan(x):
    """arctan x, float64: |x| > 1 through sign(x) pi/2 + arctan(-1/x), then |t| > tan(pi/8)
    through sign(t) pi/4 + arctan((t - sign t) / (1 + |t|)), Taylor below. No |x| on the
    differentiated path (only in the branch tests), so the gradient at 0 is 1."""
    sign = jnp.where(x < 0.0, -1.0, 1.0)
    outer = jnp.abs(x) > 1.0
    t = jnp.where(outer, -1.0 / jnp.where(outer, x, 1.0), x)  # arctan x = sign pi/2 + arctan t
    mid = jnp.abs(t) > _TAN_PI_8
    st = jnp.where(t < 0.0, -1.0, 1.0)
    u = jnp.where(mid, (t - st) / (1.0 + st * t), t)  # arctan t = st pi/4 + arctan u
    offset = jnp.where(outer, sign * (math.pi / 2), 0.0) + jnp.where(mid, st * (math.pi / 4), 0.0)
    return offset + u * _horner(u * u, _ATAN_C)
