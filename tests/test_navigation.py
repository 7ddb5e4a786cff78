"""Paper 001 Sec. IV-E navigation functions: every gradient against central differences."""
import numpy as np
import pytest

from vsim.math.navigation import (
    circle_nf,
    disk_nf,
    goal_obstacle_nf,
    in_model_space,
    interval_nf,
    model_space_nf,
    product_nf,
    product_nf_weights,
    sigma,
)

STEP = 1e-6


def numeric_gradient(function, x, step=STEP):
    """Central differences of a scalar function of a vector."""
    x = np.asarray(x, dtype=float)
    grad = np.zeros_like(x)
    for i in range(x.size):
        e = np.zeros_like(x)
        e[i] = step
        grad[i] = (function(x + e) - function(x - e)) / (2 * step)
    return grad


def assert_gradient(analytic, numeric, tol=1e-6):
    analytic, numeric = np.atleast_1d(analytic), np.atleast_1d(numeric)
    scale = max(np.linalg.norm(analytic), 1e-3)
    assert np.linalg.norm(analytic - numeric) / scale <= tol


def random_in_disk(rng, radius=0.95):
    angle, r = rng.uniform(0, 2 * np.pi), radius * np.sqrt(rng.uniform())
    return r * np.array([np.cos(angle), np.sin(angle)])


def random_z(rng, radius=0.95):
    v, u = random_in_disk(rng, radius), random_in_disk(rng, radius)
    return np.array([*v, rng.uniform(-np.pi, np.pi), rng.uniform(-radius, radius), *u])


def test_goal_obstacle_gradient_on_a_ball_in_r3():
    rng = np.random.default_rng(1)
    goal = np.array([0.2, -0.1, 0.3])

    def phi(x):
        offset = x - goal
        return goal_obstacle_nf(offset @ offset, 2 * offset, 1 - x @ x, -2 * x)

    for _ in range(20):
        x = rng.normal(size=3)
        x *= 0.9 * rng.uniform() / np.linalg.norm(x)
        assert_gradient(phi(x)[1], numeric_gradient(lambda p: phi(p)[0], x))


def test_disk_nf_gradient_goal_and_boundary():
    rng = np.random.default_rng(2)
    for _ in range(30):
        goal, u = random_in_disk(rng, 0.8), random_in_disk(rng, 0.98)
        value, grad = disk_nf(u, goal)
        assert 0.0 <= value < 1.0
        assert_gradient(grad, numeric_gradient(lambda p: disk_nf(p, goal)[0], u))
        assert disk_nf(goal, goal)[0] == 0.0 and np.allclose(disk_nf(goal, goal)[1], 0.0)
        direction = u / np.linalg.norm(u)
        steps = (1e-2, 1e-4, 1e-6)
        near = [disk_nf((1 - t) * direction, goal)[0] for t in steps]
        rim_to_goal = np.sum((direction - goal) ** 2)
        assert near[0] < near[1] < near[2]
        assert all(1.0 - phi <= 2.0 * t / rim_to_goal for phi, t in zip(near, steps))
        assert disk_nf(direction, goal)[0] == pytest.approx(1.0)


def test_circle_nf_gradient_goal_and_antipode():
    rng = np.random.default_rng(3)
    for _ in range(30):
        goal, alpha = rng.uniform(-np.pi, np.pi, 2)
        value, grad = circle_nf(alpha, goal)
        assert 0.0 <= value <= 1.0
        assert_gradient(grad, numeric_gradient(lambda a: circle_nf(a[0], goal)[0], [alpha]))
        assert circle_nf(goal, goal) == (0.0, 0.0)
        assert circle_nf(goal + np.pi, goal)[0] == pytest.approx(1.0)
        assert circle_nf(alpha + 2 * np.pi, goal)[0] == pytest.approx(value)


def test_interval_nf_gradient_goal_and_ends():
    rng = np.random.default_rng(4)
    for _ in range(30):
        goal, zeta = rng.uniform(-0.9, 0.9), rng.uniform(-0.99, 0.99)
        value, grad = interval_nf(zeta, goal)
        assert 0.0 <= value < 1.0
        assert_gradient(grad, numeric_gradient(lambda x: interval_nf(x[0], goal)[0], [zeta]))
        assert interval_nf(goal, goal) == (0.0, 0.0)
        for end in (-1.0, 1.0):
            assert interval_nf(end, goal)[0] == pytest.approx(1.0)
            assert 1.0 - interval_nf(end * (1 - 1e-6), goal)[0] <= 2e-6 / (end - goal) ** 2


def test_sigma_maps_half_line_to_unit_interval():
    assert sigma(0.0) == 0.0 and sigma(1.0) == 0.5
    assert 1.0 - sigma(1e9) < 1e-8


def test_product_nf_matches_formula_and_its_gradient():
    rng = np.random.default_rng(5)
    gains = (0.5, 2.0, 1.5)
    goal_u, goal_alpha, goal_zeta = np.array([0.1, -0.3]), 0.7, -0.2

    def factors(x):
        return [disk_nf(x[0:2], goal_u), circle_nf(x[2], goal_alpha), interval_nf(x[3], goal_zeta)]

    def composed(x):
        parts = factors(x)
        return product_nf([p[0] for p in parts], [p[1] for p in parts], gains)

    for _ in range(20):
        x = np.array([*random_in_disk(rng), rng.uniform(-3, 3), rng.uniform(-0.95, 0.95)])
        value, grads = composed(x)
        values = [p[0] for p in factors(x)]
        chi = sum(k * v / (1 - v) for k, v in zip(gains, values))
        assert value == pytest.approx(chi / (1 + chi))
        gradient = np.concatenate([grads[0], [grads[1]], [grads[2]]])
        assert_gradient(gradient, numeric_gradient(lambda p: composed(p)[0], x))


def test_product_nf_is_one_with_zero_gradient_where_a_factor_is_one():
    value, weights = product_nf_weights((0.2, 1.0, 0.1), (1.0, 1.0, 1.0))
    assert value == 1.0 and weights == [0.0, 0.0, 0.0]
    value, grads = product_nf((0.3, 1.0), (np.ones(2), 2.0), (1.0, 1.0))
    assert value == 1.0 and np.all(grads[0] == 0.0) and grads[1] == 0.0


def test_model_space_nf_gradient_on_random_interior_points():
    rng = np.random.default_rng(6)
    gains = (1.0, 0.5, 2.0, 1.5)
    for _ in range(40):
        goal, z = random_z(rng, 0.8), random_z(rng, 0.97)
        value, grad, parts = model_space_nf(z, goal, gains)
        assert 0.0 <= value < 1.0 and all(0.0 <= p < 1.0 for p in parts)
        assert_gradient(grad, numeric_gradient(lambda p: model_space_nf(p, goal, gains)[0], z))


def test_model_space_nf_is_zero_at_goal_and_tends_to_one_at_each_boundary():
    rng = np.random.default_rng(7)
    goal = random_z(rng, 0.6)
    value, grad, _ = model_space_nf(goal, goal)
    assert value == 0.0 and np.allclose(grad, 0.0)
    for _ in range(10):
        z = random_z(rng, 0.9)
        approaching = []
        for t in (1e-2, 1e-4, 1e-6):
            w = z.copy()
            w[0:2] *= (1 - t) / np.linalg.norm(w[0:2])  # v towards the rim of B
            approaching.append(model_space_nf(w, goal)[0])
        assert approaching[0] < approaching[1] < approaching[2] and 1 - approaching[2] < 1e-3
        for boundary in (1.0, -1.0):
            w = z.copy()
            w[3] = boundary * (1 - 1e-7)
            assert 1.0 - model_space_nf(w, goal)[0] < 1e-4
        w = z.copy()
        w[4:6] /= np.linalg.norm(w[4:6])
        assert model_space_nf(w, goal)[0] >= 1.0 - 1e-12


def test_model_space_nf_has_its_minimum_only_at_the_goal():
    rng = np.random.default_rng(8)
    goal = random_z(rng, 0.6)
    samples = [model_space_nf(random_z(rng), goal)[0] for _ in range(200)]
    assert min(samples) > 0.0


def test_in_model_space():
    assert in_model_space(np.zeros(6))
    assert in_model_space(np.array([1.0, 0.0, 10.0, -1.0, 0.0, 1.0]))
    assert not in_model_space(np.array([0.8, 0.7, 0.0, 0.0, 0.0, 0.0]))
    assert not in_model_space(np.array([0.0, 0.0, 0.0, 1.01, 0.0, 0.0]))
    assert not in_model_space(np.array([0.0, 0.0, 0.0, 0.0, -0.8, 0.7]))
