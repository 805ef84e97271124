"""Self-structuring RBF network (5)-(9), weight law (48), robust term (49)."""

import math

import numpy as np
import pytest

from offboard.config import replace
from offboard.control.ssnn import SelfStructuringNetwork, activations, revise_structure


def net(cfg, mode="ssnn", **over):
    c = replace(cfg, **{f"ssnn__{k}": v for k, v in over.items()}).ssnn
    return SelfStructuringNetwork(c, 6, 3, c.kw1, c.kw2, c.kmu1, c.upsilon1, c.kp5, c.kp6, mode)


def test_initial_layer_is_the_papers(cfg):
    nn = net(cfg)
    assert nn.n == 21
    grid = np.linspace(-5, 5, 21)
    np.testing.assert_allclose(nn.centres[:21], np.repeat(grid[:, None], 6, axis=1))
    assert np.all(nn.widths[:21] == 0.5) and np.all(nn.W == 0)


def test_activation_is_eq7(cfg):
    nn = net(cfg)
    Z = np.array([0.1, -0.2, 0.3, 0.0, 0.5, -0.1])
    best = activations(Z, nn.centres, nn.widths, nn.n, nn.h)
    expect = np.exp(-np.sum((Z - nn.centres[:21]) ** 2, axis=1) / (2 * 0.25))
    np.testing.assert_allclose(nn.h[:21], expect, rtol=1e-12)
    assert best == int(np.argmax(expect))


def _revise(nn, Z, cfg, **kw):
    c = cfg.ssnn
    p = dict(G_th=c.split_threshold_G, P_th=c.delete_threshold_P, nu=c.decay_nu, I_th=c.delete_index_threshold,
             n_min=c.min_neurons, n_max=c.max_neurons, max_changes=1)
    p.update(kw)
    best = activations(Z, nn.centres, nn.widths, nn.n, nn.h)
    s = nn.structure._replace(split_G=p["G_th"], delete_P=p["P_th"], nu=p["nu"], index_threshold=p["I_th"],
                              n_min=p["n_min"], n_max=p["n_max"], max_changes=p["max_changes"])
    n = revise_structure(Z, best, nn.n, nn.arrays, s)
    nn.n_arr[0] = n
    return best


@pytest.mark.parametrize("offset, splits", [(0.0, 0), (0.1, 0), (0.15, 1), (0.25, 1), (1.0, 0), (1.2, 1)])
def test_splits_exactly_when_hmax_at_most_G(cfg, offset, splits):
    """Z = offset * ones(6); the nearest centre is on the grid of step 0.5: h = exp(-6 d^2 / 0.5)."""
    nn = net(cfg)
    Z = np.full(6, offset)
    h_max = max(math.exp(-np.sum((Z - c) ** 2) / 0.5) for c in nn.centres[:21])
    best = _revise(nn, Z, cfg, nu=0.0)  # nu = 0: no deletions in this test
    assert (h_max <= 0.8) == bool(splits), h_max
    assert nn.counts[0] == splits and nn.n == 21 + splits
    if splits:  # the new neuron is (8): centre (x + c_best)/2, same width, zero weight
        np.testing.assert_allclose(nn.centres[21], 0.5 * (Z + nn.centres[best]))
        assert nn.widths[21] == nn.widths[best] and np.all(nn.W[21] == 0) and nn.index[21] == 1.0


def test_split_boundary_is_inclusive(cfg):
    """Place Z so that h_max is exactly G_th: (8) says split when h_max <= G_th."""
    nn = net(cfg, initial_neurons=21)
    d2 = -2 * 0.25 * math.log(0.8)  # ||Z - c||^2 giving h = 0.8
    Z = np.zeros(6)
    Z[0] = math.sqrt(d2)
    activations(Z, nn.centres, nn.widths, nn.n, nn.h)
    assert nn.h[10] == pytest.approx(0.8, abs=1e-15)
    nn.h[10] = 0.8  # exact
    s = nn.structure._replace(split_G=0.8, delete_P=0.3, nu=0.0, index_threshold=0.1, n_min=3, n_max=30,
                              max_changes=1)
    revise_structure(Z, 10, nn.n, nn.arrays, s)
    assert nn.counts[0] == 1


def test_prunes_by_the_censoring_index(cfg):
    """(9): I_k decays by exp(-nu) per revision while h_k <= P_th; deleted once I_k < I_th."""
    nn = net(cfg)
    nu, I_th = 0.5, 0.1
    Z = np.zeros(6)  # only the centre-0 neuron (index 10) fires; every other h_k <= P_th
    needed = math.ceil(math.log(1 / I_th) / nu)  # revisions until exp(-nu k) < I_th: 5
    for k in range(needed - 1):
        _revise(nn, Z, cfg, nu=nu, I_th=I_th, max_changes=1)
    assert nn.counts[1] == 0 and nn.n == 21
    _revise(nn, Z, cfg, nu=nu, I_th=I_th, max_changes=1)
    assert nn.counts[1] == 1 and nn.n == 20, "first deletion exactly when I_k < I_th"
    assert np.any(np.all(np.abs(nn.centres[:nn.n]) < 1e-12, axis=1)), "the active neuron survives"
    assert np.all(nn.index[:nn.n] > 0)


def test_stays_within_cap_and_floor(cfg):
    grow = net(cfg, max_neurons=25, min_neurons=4, decay_nu=0.0, revise_every_steps=1)
    rng = np.random.default_rng(0)
    for k in range(200):  # far, unseen inputs: h_max <= G_th almost every revision
        grow.step(rng.normal(0, 3, 6), np.zeros(3), 0.001)
        assert grow.n <= 25
    assert grow.n == 25 and grow.n_max_seen == 25 and grow.counts[0] == 4, "growth stops at the cap"

    prune = net(cfg, max_neurons=25, min_neurons=4, decay_nu=1.0, revise_every_steps=1)
    for k in range(200):  # one input point: only the neurons near it fire, the others are censored away
        prune.step(np.full(6, 0.05), np.zeros(3), 0.001)
        assert prune.n >= 4
    assert prune.n == 4 and prune.n_min_seen == 4, "pruning stops at the floor"


def test_rbf_and_none_modes_do_not_restructure(cfg):
    rbf, none = net(cfg, "rbf"), net(cfg, "none")
    for k in range(500):
        Z = np.full(6, 2.0 * math.sin(k / 50))
        rbf.step(Z, np.ones(3), 0.001)
        d = none.step(Z, np.ones(3), 0.001)
        assert np.all(d == 0)
    assert rbf.n == 21 and rbf.counts.sum() == 0 and none.n == 0
    assert np.all(none.robust >= 0) and np.all(none.mu_hat > 0), "the robust term (49) still adapts"


def test_learns_a_known_smooth_function_online(cfg):
    """Closed loop e_dot = f(x) - hat D - k e with the law (48): hat D converges to the unknown f."""
    c = replace(cfg, ssnn__centre_min=-3.0, ssnn__centre_max=3.0, ssnn__width=0.6, ssnn__revise_every_steps=20).ssnn
    nn = SelfStructuringNetwork(c, 1, 1, 300.0, 0.001, 0.0, 0.8, [0.0], [0.0], "ssnn")
    dt, k_fb = 0.001, 5.0
    e = 0.0

    def f(x):
        return math.sin(x) + 0.5 * x

    errs_late, scale = [], []
    for i in range(60000):
        x = 2.5 * math.sin(0.5 * i * dt)  # sweeps the domain
        d = nn.step(np.array([x]), np.array([e]), dt)[0]
        e += dt * (f(x) - d - k_fb * e)
        if i >= 50000:
            errs_late.append(f(x) - d)
            scale.append(f(x))
    rms_late = np.sqrt(np.mean(np.square(errs_late)))
    rms_f = np.sqrt(np.mean(np.square(scale)))
    assert rms_late < 0.1 * rms_f, f"estimate error {rms_late:.3f} vs signal {rms_f:.3f}"
    assert nn.counts.sum() > 0, "the structure changed while learning"


def test_robust_term_stays_nonnegative_and_bounded(cfg):
    nn = net(cfg)
    for k in range(20000):
        e2 = np.array([5.0, -5.0, 0.0]) * math.sin(k * 0.01)
        nn.step(np.zeros(6), e2, 0.001)
        assert np.all(nn.mu_hat >= 0) and np.all(np.isfinite(nn.mu_hat))
    assert np.all(nn.mu_hat < 10)
