"""Self-structuring RBF neural network (SSNN), eq. (5)-(9), with the weight law (48) and robust term (49).

* (5)/(45)  D(Z) = W*^T h(Z) + mu(Z);  the estimate is hat D = hat W^T h(Z).
* (7)       h_j(Z) = exp(-||Z - c_j||^2 / (2 b_j^2)).
* (8)       split: if h_max <= G_th, add a neuron c_new = (Z + c_best)/2, b_new = b_best, W_new = 0, where
            "best" is the most activated neuron.
* (9)       delete: at each revision, I_k <- exp(-nu) I_k for every neuron with h_k <= P_th; neuron k is removed
            when I_k < I_th. New neurons start with I = 1.
* (48)      d hat W/dt = kw_a (h(Z) e_2^T - kw_b hat W), integrated exactly over a step (h, e_2 held), so the
            leakage kw_a kw_b = 300 1/s of Table 1 is stable at any dt.
* (49)      d hat mu/dt = k_mu (tanh(e_2/Upsilon) e_2 - k5 hat mu - k6 sig^q6(hat mu)), integrated
            semi-implicitly (stable, keeps hat mu >= 0). The robust term in (47) is hat mu tanh(e_2/Upsilon).

Structure knobs the paper leaves out (docs/design.md §5), all configuration: the neuron cap and floor, nu, I_th, how often
the structure is revised, and at most ``max_changes_per_revision`` splits and deletions per revision (deleting a
neuron with a large weight makes the output jump; one at a time keeps that bounded and visible in the log).

Initial centres ([ssnn] centre_layout, OURS: the paper says only "uniformly distributed in [-5, 5]"; a full grid
of 21 points in 6-D does not exist), on the grid g_0 .. g_{N-1} = linspace(centre_min, centre_max, N):

* ``diagonal`` (default): centre j = (g_j, ..., g_j), every input coordinate takes the same grid value, so the
  centres lie on the cube's diagonal;
* ``lattice``: a rank-1 (Korobov) lattice, centre j coordinate k = g_{(j a^k + o_k) mod N}. For a coprime to N each
  coordinate is a permutation of the grid (a Latin hypercube: the same marginals as ``diagonal``), and the points
  spread over the cube; o_k puts centre (N-1)//2 on the middle grid value in every coordinate (the origin for odd
  N, as in ``diagonal``). a is the generator that maximises the smallest distance between centres (ties: the
  smallest largest correlation between two coordinates, then the smallest a): for N = 21 in 6-D, a = 2, the
  powers (1, 2, 4, 8, 16, 11), smallest distance 7.2 against 1.2 on the diagonal. Deterministic.
* ``random``: uniform in [centre_min, centre_max]^dim, from a generator seeded by ``centre_seed``.

Neurons live in fixed-capacity arrays (``max_neurons`` rows); the first ``n`` rows are active. ``mode`` selects
the variant: "ssnn" (self-structuring), "rbf" (fixed 21-neuron RBF baseline: no revision), "none" (no network:
hat D = 0, the robust term still acts).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import NamedTuple

import numpy as np

from ..config import SSNNConfig
from ..jit import njit
from .bundles import FlatEntry, carve, floats

__all__ = ["activations", "network_step", "revise_structure", "network_update", "weight_norm", "NetworkArrays",
           "NetworkGains", "NetworkStructure", "SelfStructuringNetwork", "MODES", "initial_centres",
           "lattice_generator"]

MODES = ("ssnn", "rbf", "none")


@njit
def activations(Z: np.ndarray, centres: np.ndarray, widths: np.ndarray, n: int, h: np.ndarray) -> int:
    """Eq. (7) for the first n neurons into h; returns the index of the most activated neuron."""
    best, best_h = 0, -1.0
    dim = Z.shape[0]
    for j in range(n):
        s = 0.0
        for k in range(dim):
            d = Z[k] - centres[j, k]
            s += d * d
        hj = math.exp(-s / (2.0 * widths[j] * widths[j]))
        h[j] = hj
        if hj > best_h:
            best_h, best = hj, j
    return best


class NetworkArrays(NamedTuple):
    """A network's state, in fixed-capacity arrays (``max_neurons`` rows; the first n are active)."""

    centres: np.ndarray  # (cap, input dim): c_j of (7)
    widths: np.ndarray  # (cap,): b_j of (7)
    W: np.ndarray  # (cap, outputs): hat W of (45), (48)
    index: np.ndarray  # (cap,): censoring index I_k of (9)
    h: np.ndarray  # (cap,): h(Z) of the last step, (7)
    mu_hat: np.ndarray  # (outputs,): hat mu of (49)
    d_hat: np.ndarray  # (outputs,): hat D = hat W^T h of the last step, (45)
    robust: np.ndarray  # (outputs,): hat mu tanh(e_2 / Upsilon) of the last step, (47)
    counts: np.ndarray  # int64 [splits, deletions]
    n_arr: np.ndarray  # int64 [active neuron count n, smallest n seen, largest n seen]


class NetworkGains(NamedTuple):
    """The adaptive laws' gains: (48) kw_a, kw_b; (49) kmu, upsilon, k5, k6 (per output), q6."""

    kw_a: float
    kw_b: float
    kmu: float
    upsilon: float
    k5: tuple[float, ...]
    k6: tuple[float, ...]
    q6: float


class NetworkStructure(NamedTuple):
    """How (8), (9) revise the structure ([ssnn]), and which variant runs (``mode``)."""

    use_network: bool  # False for "none": hat D = 0
    revise: bool  # True for "ssnn" only: "rbf" keeps its 21 neurons
    revise_every: int  # steps between revisions
    split_G: float  # G_th of (8)
    delete_P: float  # P_th of (9)
    nu: float  # decay of (9)
    index_threshold: float  # I_th of (9)
    n_min: int
    n_max: int
    max_changes: int  # splits and deletions per revision


@njit
def network_step(Z: np.ndarray, e2: np.ndarray, n: int, dt: float, use_network: bool, a: NetworkArrays,
                 g: NetworkGains) -> int:
    """Estimate, then adapt, for one step, with the first n neurons.

    Writes hat D = hat W^T h(Z) (45) into d_hat and hat mu tanh(e_2/Upsilon) into robust, both with the weights
    as they were at the start of the step; then advances (48) and (49). Returns the most activated neuron.
    """
    centres, widths, W, h, mu, d_hat, robust = a.centres, a.widths, a.W, a.h, a.mu_hat, a.d_hat, a.robust
    kw_a, kw_b, kmu, upsilon, k5, k6, q6 = g.kw_a, g.kw_b, g.kmu, g.upsilon, g.k5, g.k6, g.q6
    m = e2.shape[0]
    best = 0
    for k in range(m):
        d_hat[k] = 0.0
    if use_network and n > 0:
        best = activations(Z, centres, widths, n, h)
        for j in range(n):
            for k in range(m):
                d_hat[k] += W[j, k] * h[j]
        # (48), exact over the step: W' = W e^{-kw_a kw_b dt} + (1 - e^{-kw_a kw_b dt}) / kw_b * h e2^T
        if kw_b > 0.0:
            decay = math.exp(-kw_a * kw_b * dt)
            gain = (1.0 - decay) / kw_b
        else:
            decay, gain = 1.0, kw_a * dt
        for j in range(n):
            for k in range(m):
                W[j, k] = W[j, k] * decay + gain * h[j] * e2[k]
    for k in range(m):
        th = math.tanh(e2[k] / upsilon)
        robust[k] = mu[k] * th
        # (49), semi-implicit: mu' (1 + dt kmu (k5 + k6 |mu|^(q6-1))) = mu + dt kmu tanh(e2/U) e2
        num = mu[k] + dt * kmu * th * e2[k]
        den = 1.0 + dt * kmu * (k5[k] + k6[k] * abs(mu[k]) ** (q6 - 1.0))
        mu[k] = num / den
    return best


@njit
def revise_structure(Z: np.ndarray, best: int, n: int, a: NetworkArrays, s: NetworkStructure) -> int:
    """Apply (8) and (9) once to the first n neurons of ``a``, with ``a.h`` = h(Z) of the current step and ``best``
    its most activated neuron; the thresholds G_th, P_th, nu, I_th and the bounds are ``s``'s. Returns the new
    neuron count.

    counts[0] += splits, counts[1] += deletions. A neuron is deleted when I_k < I_th and it is weakly activated
    now (h_k <= P_th), smallest index first (swap with the last active row); never below n_min. Then a split
    happens exactly when h_max <= G_th (deleted neurons had h <= P_th < G_th, so h_max is unchanged unless every
    neuron is weak), never above n_max.
    """
    h, centres, widths, W, index, counts = a.h, a.centres, a.widths, a.W, a.index, a.counts
    G_th, P_th, nu, I_th = s.split_G, s.delete_P, s.nu, s.index_threshold
    n_min, n_max, max_changes = s.n_min, s.n_max, s.max_changes
    # (9): decay the censoring index of weakly activated neurons
    decay = math.exp(-nu)
    for k in range(n):
        if h[k] <= P_th:
            index[k] *= decay
    # delete up to max_changes neurons with I_k < I_th, weakest index first
    for _ in range(max_changes):
        if n <= n_min:
            break
        worst, worst_i = -1, I_th
        for k in range(n):
            if index[k] < worst_i and h[k] <= P_th:
                worst_i, worst = index[k], k
        if worst < 0:
            break
        last = n - 1
        if worst == best:
            best = -1  # the most activated neuron is being removed (possible only if h_max <= P_th)
        elif best == last:
            best = worst
        centres[worst, :] = centres[last, :]
        widths[worst] = widths[last]
        W[worst, :] = W[last, :]
        index[worst] = index[last]
        h[worst] = h[last]
        n = last
        counts[1] += 1
    # (8): split when no neuron is activated above G_th
    h_max = 0.0
    for k in range(n):
        if h[k] > h_max:
            h_max, best = h[k], k
    if h_max <= G_th and n < n_max and n > 0 and max_changes > 0:
        for k in range(Z.shape[0]):
            centres[n, k] = 0.5 * (Z[k] + centres[best, k])
        widths[n] = widths[best]
        W[n, :] = 0.0
        index[n] = 1.0
        n += 1
        counts[0] += 1
    return n


@njit
def network_update(Z: np.ndarray, e2: np.ndarray, step: int, dt: float, a: NetworkArrays, g: NetworkGains,
                   s: NetworkStructure) -> None:
    """One full SSNN step: estimate + adapt (network_step), then revise by (8), (9) when ``step`` is due.

    n_arr[0] is the active neuron count, n_arr[1], n_arr[2] the smallest and largest count seen.
    """
    n_arr = a.n_arr
    n = n_arr[0]
    best = network_step(Z, e2, n, dt, s.use_network, a, g)
    if s.revise and (step + 1) % s.revise_every == 0:
        n = revise_structure(Z, best, n, a, s)
        n_arr[0] = n
        if n < n_arr[1]:
            n_arr[1] = n
        if n > n_arr[2]:
            n_arr[2] = n


_UPDATE = FlatEntry(network_update)


@njit
def weight_norm(W: np.ndarray, n: int) -> float:
    """||hat W||_F over the first n neurons (Fig. 12)."""
    s = 0.0
    for j in range(n):
        for a in range(W.shape[1]):
            s += W[j, a] * W[j, a]
    return math.sqrt(s)


def lattice_generator(n: int, dim: int) -> int:
    """The generator a of the ``lattice`` layout (module docstring): maximin distance, then least correlation."""
    if n < 3:
        return 1
    best_key, best_a = None, 1
    for a in range(1, n):
        if math.gcd(a, n) != 1:
            continue
        idx = _lattice_indices(n, dim, a)
        diff = idx[:, None, :] - idx[None, :, :]
        dist = np.sqrt((diff.astype(float) ** 2).sum(axis=2))[np.triu_indices(n, 1)].min()
        corr = np.corrcoef(idx.T.astype(float)) if dim > 1 else np.ones((1, 1))
        worst = np.abs(corr[~np.eye(dim, dtype=bool)]).max() if dim > 1 else 0.0
        key = (-round(float(dist), 9), round(float(worst), 9), a)
        if best_key is None or key < best_key:
            best_key, best_a = key, a
    return best_a


def _lattice_indices(n: int, dim: int, a: int) -> np.ndarray:
    mid = (n - 1) // 2
    gens = [pow(a, k, n) for k in range(dim)]
    return np.array([[(j * g + mid - mid * g) % n for g in gens] for j in range(n)])


def initial_centres(layout: str, n: int, dim: int, lo: float, hi: float, seed: int = 0) -> np.ndarray:
    """The n initial centres (n, dim) of a layout (module docstring): diagonal, lattice or random."""
    grid = np.linspace(lo, hi, n)
    if layout == "diagonal":
        return np.repeat(grid[:, None], dim, axis=1)  # centre j = grid value j on every input dimension
    if layout == "lattice":
        return grid[_lattice_indices(n, dim, lattice_generator(n, dim))]
    if layout == "random":
        return np.random.default_rng(seed).uniform(lo, hi, size=(n, dim))
    raise ValueError(f"unknown centre layout {layout!r}")


@dataclass
class SelfStructuringNetwork:
    """One SSNN (input dim, m outputs) with its adaptive laws; see the module docstring for the equations.

    ``kw_a, kw_b`` are (kw1, kw2) for the position network and (kw3, kw4) for the attitude network;
    ``kmu, upsilon, k5, k6`` likewise (k_mu1, Upsilon_1, k_p5, k_p6) or (k_mu2, Upsilon_2, k_a5, k_a6).
    """

    cfg: SSNNConfig
    input_dim: int
    outputs: int
    kw_a: float
    kw_b: float
    kmu: float
    upsilon: float
    k5: np.ndarray
    k6: np.ndarray
    mode: str = "ssnn"
    steps: int = field(init=False, default=0)

    def __post_init__(self):
        if self.mode not in MODES:
            raise ValueError(f"unknown network mode {self.mode!r}; expected one of {MODES}")
        c = self.cfg
        cap = c.max_neurons
        self.centres = np.zeros((cap, self.input_dim))
        self.widths = np.zeros(cap)
        self.W = np.zeros((cap, self.outputs))
        self.index = np.zeros(cap)
        self.h = np.zeros(cap)
        self.counts = np.zeros(2, dtype=np.int64)  # [splits, deletions]
        self.n_arr = np.zeros(3, dtype=np.int64)  # [n, min seen, max seen]
        self.d_hat = np.zeros(self.outputs)
        self.robust = np.zeros(self.outputs)
        self.mu_hat = np.zeros(self.outputs)
        carve([(self, n) for n in ("centres", "widths", "W", "index", "h", "d_hat", "robust", "mu_hat")])
        carve([(self, "counts"), (self, "n_arr")], np.int64)  # (two buffers: one array each to unbox)
        self.arrays = NetworkArrays(centres=self.centres, widths=self.widths, W=self.W, index=self.index, h=self.h,
                                    mu_hat=self.mu_hat, d_hat=self.d_hat, robust=self.robust, counts=self.counts,
                                    n_arr=self.n_arr)
        self.gains = NetworkGains(kw_a=float(self.kw_a), kw_b=float(self.kw_b), kmu=float(self.kmu),
                                  upsilon=float(self.upsilon), k5=floats(self.k5), k6=floats(self.k6),
                                  q6=float(c.q6))
        self.structure = NetworkStructure(
            use_network=self.mode != "none", revise=self.mode == "ssnn", revise_every=int(c.revise_every_steps),
            split_G=float(c.split_threshold_G), delete_P=float(c.delete_threshold_P), nu=float(c.decay_nu),
            index_threshold=float(c.delete_index_threshold), n_min=int(c.min_neurons), n_max=int(c.max_neurons),
            max_changes=int(c.max_changes_per_revision))
        self._update = _UPDATE.bind(a=self.arrays, g=self.gains, s=self.structure)
        self._layout = initial_centres(c.centre_layout, c.initial_neurons, self.input_dim, c.centre_min,
                                       c.centre_max, c.centre_seed)
        self.reset()

    def reset(self) -> None:
        c = self.cfg
        n0 = c.initial_neurons if self.mode != "none" else 0
        self.centres[:] = 0.0
        if n0:
            self.centres[:n0, :] = self._layout

        self.widths[:] = c.width
        self.W[:] = 0.0  # hat W(0) = 0 (Section IV)
        self.index[:] = 1.0
        self.h[:] = 0.0
        self.mu_hat[:] = 0.0
        self.d_hat[:] = 0.0
        self.robust[:] = 0.0
        self.counts[:] = 0
        self.n_arr[:] = n0
        self.steps = 0

    def step(self, Z: np.ndarray, e2: np.ndarray, dt_s: float) -> np.ndarray:
        """hat D(Z) for this step (then adapt by (48), (49), and revise by (8), (9) when due). Returns hat D."""
        bound = self._update
        bound.call(np.asarray(Z, dtype=float), np.asarray(e2, dtype=float), self.steps, dt_s, *bound.args)
        self.steps += 1
        return self.d_hat

    @property
    def n(self) -> int:
        return int(self.n_arr[0])

    @property
    def n_min_seen(self) -> int:
        return int(self.n_arr[1])

    @property
    def n_max_seen(self) -> int:
        return int(self.n_arr[2])

    @property
    def weight_norm(self) -> float:
        """||hat W||_F over the active neurons (Fig. 12)."""
        return weight_norm(self.W, self.n)

    @property
    def splits(self) -> int:
        return int(self.counts[0])

    @property
    def prunes(self) -> int:
        return int(self.counts[1])
