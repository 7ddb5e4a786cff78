"""Navigation functions (Rimon & Koditschek) of paper 001 Sec. IV-E: values and gradients.

The NFs return ``(value, gradient)``. The building blocks are the
goal/obstacle quotient phi = gamma / (gamma + beta) of eq. (33) on the closed
unit disk B (34), the circle S^1 (35) and the interval [-1, 1] (36), and the
product composition (37) of NFs on a Cartesian product,

    phi_tilde = sigma(sum_i kappa_i phi_i / (1 - phi_i)),   sigma(x) = x / (1 + x).

:func:`model_space_nf` assembles (37) on the model space
Z = B x S^1 x [-1, 1] x B of eq. (27), with z ordered (v1, v2, alpha, zeta, u1, u2).

The functions are meant for their domains (:func:`in_model_space`); callers test
the domain first. Where a factor has phi_i >= 1 (its boundary, or the antipode
on S^1), :func:`product_nf` returns the value 1 and a zero gradient.
"""
from __future__ import annotations

import math

import numpy as np


def goal_obstacle_nf(gamma, grad_gamma, beta, grad_beta):
    """Eq. (33): phi = gamma / (gamma + beta) from a goal function and an obstacle function.

    ``gamma`` >= 0 vanishes only at the goal, ``beta`` vanishes only on the
    boundary; the gradients may be floats (1-D domains) or arrays.
    """
    total = gamma + beta
    phi = gamma / total
    grad = (beta * grad_gamma - gamma * grad_beta) / (total * total)
    return phi, grad


def _disk_terms(u1: float, u2: float, goal1: float, goal2: float) -> tuple[float, float, float]:
    """Eq. (34) with eq. (33) in scalars: (phi, dphi/du1, dphi/du2)."""
    offset1, offset2 = u1 - goal1, u2 - goal2
    gamma = offset1 * offset1 + offset2 * offset2
    beta = 1.0 - u1 * u1 - u2 * u2
    phi, grad1 = goal_obstacle_nf(gamma, 2.0 * offset1, beta, -2.0 * u1)
    _, grad2 = goal_obstacle_nf(gamma, 2.0 * offset2, beta, -2.0 * u2)
    return phi, grad1, grad2


def disk_nf(u: np.ndarray, goal: np.ndarray) -> tuple[float, np.ndarray]:
    """Eq. (34): NF on the closed unit disk B, gamma = ||u - u*||^2, beta = 1 - ||u||^2."""
    phi, grad1, grad2 = _disk_terms(float(u[0]), float(u[1]), float(goal[0]), float(goal[1]))
    return phi, np.array([grad1, grad2])


def circle_nf(alpha: float, goal: float) -> tuple[float, float]:
    """Eq. (35): phi_2 = (1 - cos(alpha - alpha*)) / 2 on S^1 (maximum 1 at the antipode)."""
    delta = float(alpha) - float(goal)
    return 0.5 * (1.0 - math.cos(delta)), 0.5 * math.sin(delta)


def interval_nf(zeta: float, goal: float) -> tuple[float, float]:
    """Eq. (36): NF on [-1, 1] with gamma = (zeta - zeta*)^2 and beta = 1 - zeta^2."""
    zeta = float(zeta)
    offset = zeta - float(goal)
    return goal_obstacle_nf(offset * offset, 2.0 * offset, 1.0 - zeta * zeta, -2.0 * zeta)


def sigma(x: float) -> float:
    """The diffeomorphism sigma(x) = x / (1 + x) of [0, inf] onto [0, 1] used in eq. (37)."""
    return x / (1.0 + x)


def product_nf_weights(values, gains) -> tuple[float, list[float]]:
    """Eq. (37): the composed value and the chain-rule weights d phi_tilde / d phi_i.

    With chi = sum_i kappa_i phi_i / (1 - phi_i): d phi_tilde / d phi_i =
    sigma'(chi) kappa_i / (1 - phi_i)^2, sigma'(chi) = 1 / (1 + chi)^2. Where some
    phi_i >= 1 (on or beyond a factor's boundary, or at the antipode of the S^1
    factor) the value is 1 and the weights are zero.
    """
    if max(values) >= 1.0:
        return 1.0, [0.0] * len(values)
    chi = 0.0
    for kappa, phi in zip(gains, values):
        chi += kappa * phi / (1.0 - phi)
    dsigma = 1.0 / ((1.0 + chi) * (1.0 + chi))
    weights = [dsigma * kappa / ((1.0 - phi) * (1.0 - phi)) for kappa, phi in zip(gains, values)]
    return sigma(chi), weights


def product_nf(values, gradients, gains) -> tuple[float, list]:
    """Eq. (37): compose NFs phi_i on the factors of a product into one NF on the product.

    Returns the value and the gradient on each factor (same shapes as ``gradients``).
    """
    phi, weights = product_nf_weights(values, gains)
    return phi, [weight * grad for weight, grad in zip(weights, gradients)]


def model_space_nf(z: np.ndarray, goal: np.ndarray, gains=(1.0, 1.0, 1.0, 1.0)):
    """Eq. (37) on Z = B x S^1 x [-1, 1] x B, z = (v1, v2, alpha, zeta, u1, u2).

    ``gains`` are (kappa_1, kappa_2, kappa_3, kappa_4) for v, alpha, zeta and u.
    Returns ``(phi_tilde, gradient (6,), parts)`` where ``parts`` holds the four
    factor NFs (phi_1(v), phi_2(alpha), phi_3(zeta), phi_1(u)).
    """
    v1, v2, alpha, zeta, u1, u2 = np.asarray(z, dtype=float).tolist()
    goal = np.asarray(goal, dtype=float).tolist()
    phi_v, dv1, dv2 = _disk_terms(v1, v2, goal[0], goal[1])
    phi_alpha, dalpha = circle_nf(alpha, goal[2])
    phi_zeta, dzeta = interval_nf(zeta, goal[3])
    phi_u, du1, du2 = _disk_terms(u1, u2, goal[4], goal[5])
    parts = (phi_v, phi_alpha, phi_zeta, phi_u)
    phi, (w_v, w_alpha, w_zeta, w_u) = product_nf_weights(parts, gains)
    gradient = np.array(
        [w_v * dv1, w_v * dv2, w_alpha * dalpha, w_zeta * dzeta, w_u * du1, w_u * du2]
    )
    return phi, gradient, parts


def in_model_space(z: np.ndarray) -> bool:
    """True when z lies in Z = B x S^1 x [-1, 1] x B (closed), eq. (27)."""
    z = np.asarray(z, dtype=float)
    return bool(z[0] ** 2 + z[1] ** 2 <= 1.0 and abs(z[3]) <= 1.0 and z[4] ** 2 + z[5] ** 2 <= 1.0)
