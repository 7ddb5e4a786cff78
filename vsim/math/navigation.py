"""Navigation functions (Rimon & Koditschek) of paper 001 Sec. IV-E: values and gradients, batched.

The NFs return ``(value, gradient)`` over a leading batch axis: values (n,), and gradients (n, k) on a
k-dimensional domain, derivatives (n,) on a 1-dimensional one (S^1, [-1, 1]). The building blocks are the
goal/obstacle quotient phi = gamma / (gamma + beta) of eq. (33) on the closed
unit disk B (34), the circle S^1 (35) and the interval [-1, 1] (36), and the
product composition (37) of NFs on a Cartesian product,

    phi_tilde = sigma(sum_i kappa_i phi_i / (1 - phi_i)),   sigma(x) = x / (1 + x).

:func:`model_space_nf` assembles (37) on the model space
Z = B x S^1 x [-1, 1] x B of eq. (27), with z ordered (v1, v2, alpha, zeta, u1, u2).

The functions are meant for their domains (Z, eq. (27)); callers mask the rows
outside. Where a factor has phi_i >= 1 (its boundary, or the antipode on S^1),
:func:`product_nf` gives the value 1 and a zero gradient.
"""
from __future__ import annotations

import numpy as np


def goal_obstacle_nf(gamma, grad_gamma, beta, grad_beta) -> tuple[np.ndarray, np.ndarray]:
    """Eq. (33): phi = gamma / (gamma + beta) from a goal function and an obstacle function.

    ``gamma`` (n,) >= 0 vanishes only at the goal, ``beta`` (n,) vanishes only on the
    boundary; their gradients are (n, k). grad phi = (beta grad gamma - gamma grad beta) / (gamma + beta)^2.
    """
    gamma, beta = np.asarray(gamma, dtype=float), np.asarray(beta, dtype=float)
    total = gamma + beta
    phi = gamma / total
    grad = (beta[..., None] * grad_gamma - gamma[..., None] * grad_beta) / (total * total)[..., None]
    return phi, grad


def disk_nf(u: np.ndarray, goal: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Eq. (34): NF on the closed unit disk B, gamma = ||u - u*||^2, beta = 1 - ||u||^2; u (n, 2), goal (n, 2)."""
    u = np.asarray(u, dtype=float)
    offset = u - goal
    return goal_obstacle_nf(np.sum(offset * offset, axis=-1), 2.0 * offset, 1.0 - np.sum(u * u, axis=-1), -2.0 * u)


def circle_nf(alpha: np.ndarray, goal: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Eq. (35): phi_2 = (1 - cos(alpha - alpha*)) / 2 on S^1 (maximum 1 at the antipode), and its derivative."""
    delta = np.asarray(alpha, dtype=float) - goal
    return 0.5 * (1.0 - np.cos(delta)), 0.5 * np.sin(delta)


def interval_nf(zeta: np.ndarray, goal: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Eq. (36): NF on [-1, 1] with gamma = (zeta - zeta*)^2 and beta = 1 - zeta^2, and its derivative."""
    zeta = np.asarray(zeta, dtype=float)
    offset = zeta - goal
    phi, grad = goal_obstacle_nf(offset * offset, 2.0 * offset[..., None], 1.0 - zeta * zeta, -2.0 * zeta[..., None])
    return phi, grad[..., 0]


def sigma(x):
    """The diffeomorphism sigma(x) = x / (1 + x) of [0, inf] onto [0, 1] used in eq. (37) (and paper 000's eq. 3)."""
    return x / (1.0 + x)


def sigma_derivative(x):
    """sigma'(x) = 1 / (1 + x)^2."""
    return 1.0 / ((1.0 + x) * (1.0 + x))


def product_nf_weights(values, gains) -> tuple[np.ndarray, np.ndarray]:
    """Eq. (37): the composed value (n,) and the chain-rule weights d phi_tilde / d phi_i (n, m).

    ``values`` (n, m) are the factors' phi_i, ``gains`` (m,) the kappa_i. With
    chi = sum_i kappa_i phi_i / (1 - phi_i): d phi_tilde / d phi_i =
    sigma'(chi) kappa_i / (1 - phi_i)^2, sigma'(chi) = 1 / (1 + chi)^2. Where some
    phi_i >= 1 (on or beyond a factor's boundary, or at the antipode of the S^1
    factor) the value is 1 and the weights are zero.
    """
    values = np.asarray(values, dtype=float)
    gains = np.asarray(gains, dtype=float)
    saturated = np.max(values, axis=-1) >= 1.0
    inside = np.where(saturated[..., None], 0.0, values)  # keeps 1 / (1 - phi) finite on the saturated rows
    chi = np.sum(gains * inside / (1.0 - inside), axis=-1)
    weights = sigma_derivative(chi)[..., None] * gains / ((1.0 - inside) * (1.0 - inside))
    return np.where(saturated, 1.0, sigma(chi)), np.where(saturated[..., None], 0.0, weights)


def product_nf(values, gradients, gains) -> tuple[np.ndarray, list[np.ndarray]]:
    """Eq. (37): compose NFs phi_i on the factors of a product into one NF on the product.

    ``values`` (n, m), ``gradients`` a list of m arrays (n, k_i), one per factor (k_i = 1 for a
    1-dimensional factor). Returns the value (n,) and the gradient on each factor (the same shapes).
    """
    phi, weights = product_nf_weights(values, gains)
    return phi, [weights[..., i, None] * np.asarray(grad, dtype=float) for i, grad in enumerate(gradients)]


def model_space_nf(z: np.ndarray, goal: np.ndarray, gains=(1.0, 1.0, 1.0, 1.0)):
    """Eq. (37) on Z = B x S^1 x [-1, 1] x B, z = (v1, v2, alpha, zeta, u1, u2), z and goal (n, 6).

    ``gains`` are (kappa_1, kappa_2, kappa_3, kappa_4) for v, alpha, zeta and u.
    Returns ``(phi_tilde (n,), gradient (n, 6), parts (n, 4))`` where ``parts`` holds the four
    factor NFs (phi_1(v), phi_2(alpha), phi_3(zeta), phi_1(u)).
    """
    z, goal = np.asarray(z, dtype=float), np.asarray(goal, dtype=float)
    phi_v, grad_v = disk_nf(z[..., 0:2], goal[..., 0:2])
    phi_alpha, grad_alpha = circle_nf(z[..., 2], goal[..., 2])
    phi_zeta, grad_zeta = interval_nf(z[..., 3], goal[..., 3])
    phi_u, grad_u = disk_nf(z[..., 4:6], goal[..., 4:6])
    parts = np.stack([phi_v, phi_alpha, phi_zeta, phi_u], axis=-1)
    phi, gradients = product_nf(parts, [grad_v, grad_alpha[..., None], grad_zeta[..., None], grad_u], gains)
    return phi, np.concatenate(gradients, axis=-1), parts
