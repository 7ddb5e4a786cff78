"""Paper 001 Sec. IV-E navigation functions: every gradient against central differences, over batches."""
import numpy as np
import pytest

from vsim.math.navigation import (
    circle_nf,
    disk_nf,
    goal_obstacle_nf,
    interval_nf,
    model_space_nf,
    product_nf,
    product_nf_weights,
    sigma,
    sigma_derivative,
)

STEP = 1e-6


def numeric_gradient(function, x, step=STEP):
    """Central differences (n, k) of a batched scalar function (n, k) -> (n,)."""
    x = np.asarray(x, dtype=float)
    columns = []
    for e in np.eye(x.shape[-1]):
        columns.append((function(x + step * e) - function(x - step * e)) / (2 * step))
    return np.stack(columns, axis=-1)


def assert_gradient(analytic, numeric, tol=1e-6):
    """Row by row: |analytic - numeric| / max(|analytic|, 1e-3) <= tol."""
    analytic, numeric = np.asarray(analytic), np.asarray(numeric)
    analytic, numeric = analytic.reshape(len(analytic), -1), numeric.reshape(len(numeric), -1)
    scale = np.maximum(np.linalg.norm(analytic, axis=1), 1e-3)
    assert np.all(np.linalg.norm(analytic - numeric, axis=1) / scale <= tol)


def random_in_disk(rng, count, radius=0.95):
    angle, r = rng.uniform(0, 2 * np.pi, count), radius * np.sqrt(rng.uniform(size=count))
    return r[:, None] * np.column_stack([np.cos(angle), np.sin(angle)])


def random_z(rng, count, radius=0.95):
    v, u = random_in_disk(rng, count, radius), random_in_disk(rng, count, radius)
    return np.column_stack([v, rng.uniform(-np.pi, np.pi, count), rng.uniform(-radius, radius, count), u])


def test_goal_obstacle_gradient_on_a_ball_in_r3():
    rng = np.random.default_rng(1)
    goal = np.array([0.2, -0.1, 0.3])

    def phi(x):
        offset = x - goal
        return goal_obstacle_nf(np.sum(offset * offset, -1), 2 * offset, 1 - np.sum(x * x, -1), -2 * x)

    x = rng.normal(size=(20, 3))
    x *= 0.9 * rng.uniform(size=(20, 1)) / np.linalg.norm(x, axis=1, keepdims=True)
    assert_gradient(phi(x)[1], numeric_gradient(lambda p: phi(p)[0], x))


def test_disk_nf_gradient_goal_and_boundary():
    rng = np.random.default_rng(2)
    goal, u = random_in_disk(rng, 30, 0.8), random_in_disk(rng, 30, 0.98)
    value, grad = disk_nf(u, goal)
    assert value.shape == (30,) and grad.shape == (30, 2)
    assert np.all((0.0 <= value) & (value < 1.0))
    assert_gradient(grad, numeric_gradient(lambda p: disk_nf(p, goal)[0], u))
    at_goal, grad_at_goal = disk_nf(goal, goal)
    assert np.all(at_goal == 0.0) and np.allclose(grad_at_goal, 0.0)
    direction = u / np.linalg.norm(u, axis=1, keepdims=True)
    steps = (1e-2, 1e-4, 1e-6)
    near = np.array([disk_nf((1 - t) * direction, goal)[0] for t in steps])
    rim_to_goal = np.sum((direction - goal) ** 2, axis=1)
    assert np.all(near[0] < near[1]) and np.all(near[1] < near[2])
    assert np.all(1.0 - near <= 2.0 * np.array(steps)[:, None] / rim_to_goal)
    assert np.allclose(disk_nf(direction, goal)[0], 1.0)


def test_circle_nf_gradient_goal_and_antipode():
    rng = np.random.default_rng(3)
    goal, alpha = rng.uniform(-np.pi, np.pi, (2, 30))
    value, grad = circle_nf(alpha, goal)
    assert np.all((0.0 <= value) & (value <= 1.0))
    assert_gradient(grad, numeric_gradient(lambda a: circle_nf(a[:, 0], goal)[0], alpha[:, None]))
    at_goal, grad_at_goal = circle_nf(goal, goal)
    assert np.all(at_goal == 0.0) and np.all(grad_at_goal == 0.0)
    assert np.allclose(circle_nf(goal + np.pi, goal)[0], 1.0)
    assert np.allclose(circle_nf(alpha + 2 * np.pi, goal)[0], value)


def test_interval_nf_gradient_goal_and_ends():
    rng = np.random.default_rng(4)
    goal, zeta = rng.uniform(-0.9, 0.9, 30), rng.uniform(-0.99, 0.99, 30)
    value, grad = interval_nf(zeta, goal)
    assert np.all((0.0 <= value) & (value < 1.0))
    assert_gradient(grad, numeric_gradient(lambda x: interval_nf(x[:, 0], goal)[0], zeta[:, None]))
    at_goal, grad_at_goal = interval_nf(goal, goal)
    assert np.all(at_goal == 0.0) and np.all(grad_at_goal == 0.0)
    for end in (-1.0, 1.0):
        assert np.allclose(interval_nf(np.full(30, end), goal)[0], 1.0)
        assert np.all(1.0 - interval_nf(np.full(30, end * (1 - 1e-6)), goal)[0] <= 2e-6 / (end - goal) ** 2)


def test_sigma_maps_half_line_to_unit_interval():
    assert sigma(0.0) == 0.0 and sigma(1.0) == 0.5
    assert 1.0 - sigma(1e9) < 1e-8


def test_sigma_derivative_is_the_central_difference_of_sigma():
    x, step = np.array([0.0, 0.3, 2.0, 40.0]), 1e-6
    numeric = (sigma(x + step) - sigma(np.maximum(x - step, 0.0))) / (x + step - np.maximum(x - step, 0.0))
    assert np.allclose(sigma_derivative(x), numeric, rtol=1e-6, atol=1e-9)


def test_product_nf_matches_formula_and_its_gradient():
    rng = np.random.default_rng(5)
    gains = (0.5, 2.0, 1.5)
    goal_u, goal_alpha, goal_zeta = np.array([0.1, -0.3]), 0.7, -0.2

    def factors(x):
        return [disk_nf(x[:, 0:2], goal_u), circle_nf(x[:, 2], goal_alpha), interval_nf(x[:, 3], goal_zeta)]

    def composed(x):
        parts = factors(x)
        values = np.stack([p[0] for p in parts], axis=-1)
        gradients = [parts[0][1], parts[1][1][:, None], parts[2][1][:, None]]
        return product_nf(values, gradients, gains)

    x = np.column_stack([random_in_disk(rng, 20), rng.uniform(-3, 3, 20), rng.uniform(-0.95, 0.95, 20)])
    value, grads = composed(x)
    values = np.stack([p[0] for p in factors(x)], axis=-1)
    chi = np.sum(np.array(gains) * values / (1 - values), axis=-1)
    assert np.allclose(value, chi / (1 + chi), rtol=1e-12)
    assert_gradient(np.concatenate(grads, axis=-1), numeric_gradient(lambda p: composed(p)[0], x))


def test_product_nf_is_one_with_zero_gradient_where_a_factor_is_one():
    value, weights = product_nf_weights(np.array([[0.2, 1.0, 0.1], [0.2, 0.3, 0.1]]), (1.0, 1.0, 1.0))
    assert value[0] == 1.0 and np.all(weights[0] == 0.0)
    assert value[1] < 1.0 and np.all(weights[1] > 0.0)
    value, grads = product_nf(np.array([[0.3, 1.0]]), [np.ones((1, 2)), np.full((1, 1), 2.0)], (1.0, 1.0))
    assert value[0] == 1.0 and np.all(grads[0] == 0.0) and np.all(grads[1] == 0.0)


def test_model_space_nf_gradient_on_random_interior_points():
    rng = np.random.default_rng(6)
    gains = (1.0, 0.5, 2.0, 1.5)
    goal, z = random_z(rng, 40, 0.8), random_z(rng, 40, 0.97)
    value, grad, parts = model_space_nf(z, goal, gains)
    assert value.shape == (40,) and grad.shape == (40, 6) and parts.shape == (40, 4)
    assert np.all((0.0 <= value) & (value < 1.0)) and np.all((0.0 <= parts) & (parts < 1.0))
    assert_gradient(grad, numeric_gradient(lambda p: model_space_nf(p, goal, gains)[0], z))


def test_model_space_nf_is_zero_at_goal_and_tends_to_one_at_each_boundary():
    rng = np.random.default_rng(7)
    goal = random_z(rng, 1, 0.6)
    value, grad, _ = model_space_nf(goal, goal)
    assert value[0] == 0.0 and np.allclose(grad, 0.0)
    z = random_z(rng, 10, 0.9)
    approaching = []
    for t in (1e-2, 1e-4, 1e-6):
        w = z.copy()
        w[:, 0:2] *= (1 - t) / np.linalg.norm(w[:, 0:2], axis=1, keepdims=True)  # v towards the rim of B
        approaching.append(model_space_nf(w, goal)[0])
    assert np.all(approaching[0] < approaching[1]) and np.all(approaching[1] < approaching[2])
    assert np.all(1 - approaching[2] < 1e-3)
    for boundary in (1.0, -1.0):
        w = z.copy()
        w[:, 3] = boundary * (1 - 1e-7)
        assert np.all(1.0 - model_space_nf(w, goal)[0] < 1e-4)
    w = z.copy()
    w[:, 4:6] /= np.linalg.norm(w[:, 4:6], axis=1, keepdims=True)
    assert np.all(model_space_nf(w, goal)[0] >= 1.0 - 1e-12)


def test_model_space_nf_has_its_minimum_only_at_the_goal():
    rng = np.random.default_rng(8)
    goal = random_z(rng, 1, 0.6)
    assert np.min(model_space_nf(random_z(rng, 200), goal)[0]) > 0.0


def test_model_space_nf_batch_equals_rows():
    rng = np.random.default_rng(9)
    goal, z = random_z(rng, 25, 0.8), random_z(rng, 25, 0.97)
    z[3, 4:6] = [0.6, 0.8]  # a row on the boundary of the u disk: value 1, zero gradient
    batch = model_space_nf(z, goal, (1.0, 0.5, 2.0, 1.5))
    assert batch[0][3] == 1.0 and np.all(batch[1][3] == 0.0)
    for i in range(len(z)):
        row = model_space_nf(z[i : i + 1], goal[i : i + 1], (1.0, 0.5, 2.0, 1.5))
        for whole, single in zip(batch, row):
            assert np.allclose(whole[i : i + 1], single, rtol=1e-14, atol=0.0)


@pytest.mark.parametrize("shape", [(), (3, 2)])
def test_model_space_nf_takes_any_leading_shape(shape):
    rng = np.random.default_rng(10)
    z = random_z(rng, int(np.prod(shape)), 0.9).reshape(shape + (6,))
    value, grad, parts = model_space_nf(z, np.zeros(6))
    assert value.shape == shape and grad.shape == shape + (6,) and parts.shape == shape + (4,)
