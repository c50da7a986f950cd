"""The comparator's search strategies: separable CMA-ES, full CMA-ES and the 2009 winner's tiny GA.

Steps 1–9 of :mod:`pisrl.comparators.evolution`'s docstring, as objects with one interface:
``ask(rng) -> (z, candidates)``, ``tell(z, returns, candidates)``, ``mean``, ``sigma``,
``state()`` / ``restore(state)`` (JSON, for the run's checkpoint).

* :class:`SepCMA` — N(m, σ²·diag C) (Ros & Hansen 2008), optionally with mirrored pairs;
* :class:`FullCMA` — N(m, σ²·C) with the full n × n covariance (Hansen's tutorial, 2016);
* :class:`TinyGA` — elitism, tournament, tiny blend crossover and tiny Gaussian mutation (D27).

Every number of an update is computed by a compiled loop of fixed order, never by BLAS or
LAPACK, whose kernels (and so whose roundings) depend on the CPU: the weighted sums over the μ
best candidates run in rank order, the norms and matrix–vector products in index order, and the
eigendecomposition of the full covariance is a cyclic Jacobi iteration with its eigenpairs sorted
by value (:func:`jacobi_eigh`). The normals come from :func:`pisrl.portable.standard_normal`,
``exp`` and ``log`` from :mod:`pisrl.portable`. So a run gives the same bytes on every machine.

Imports: numpy, numba and :mod:`pisrl.portable` only.
"""

from __future__ import annotations

import math

import numba
import numpy as np

from pisrl import portable


# ---------------------------------------------------------------------------------------------
# The algebra, compiled (fixed order)
# ---------------------------------------------------------------------------------------------
@numba.njit(cache=True)
def weighted_rows(weights, rows, order):
    """Σₖ weights[k]·rows[order[k]] (n,), summed over k = 0, 1, … (rank order)."""
    n = rows.shape[1]
    out = np.zeros(n)
    for k in range(order.shape[0]):
        w = weights[k]
        r = order[k]
        for j in range(n):
            out[j] += w * rows[r, j]
    return out


@numba.njit(cache=True)
def weighted_squares(weights, rows, order, scale):
    """Σₖ weights[k]·(scale∘rows[order[k]])² (n,), summed in rank order."""
    n = rows.shape[1]
    out = np.zeros(n)
    for k in range(order.shape[0]):
        w = weights[k]
        r = order[k]
        for j in range(n):
            y = scale[j] * rows[r, j]
            out[j] += w * (y * y)
    return out


@numba.njit(cache=True)
def sum_in_order(x):
    """Σᵢ xᵢ in index order."""
    acc = 0.0
    for i in range(x.shape[0]):
        acc += x[i]
    return acc


@numba.njit(cache=True)
def transform_rows(z, d, b):
    """Rows y_k = B·(d∘z_k) for z (λ, n), d (n,), B (n, n)."""
    lam, n = z.shape
    out = np.zeros((lam, n))
    for k in range(lam):
        for i in range(n):
            acc = 0.0
            for j in range(n):
                acc += b[i, j] * (d[j] * z[k, j])
            out[k, i] = acc
    return out


@numba.njit(cache=True)
def rank_mu_update(c, keep, c_1, p_c, c_mu, weights, y, order):
    """C ← keep·C + c₁·p_c·p_cᵀ + c_μ·Σₖ wₖ·y_k·y_kᵀ (y's rows in rank order), symmetric by
    construction: each (i, j) with i ≤ j is computed once and mirrored."""
    n = c.shape[0]
    out = np.empty((n, n))
    for i in range(n):
        for j in range(i, n):
            acc = 0.0
            for k in range(order.shape[0]):
                r = order[k]
                acc += weights[k] * (y[r, i] * y[r, j])
            v = keep * c[i, j] + c_1 * (p_c[i] * p_c[j]) + c_mu * acc
            out[i, j] = v
            out[j, i] = v
    return out


@numba.njit(cache=True)
def jacobi_eigh(a, max_sweeps=100):
    """Eigenvalues (ascending) and eigenvectors (columns) of the symmetric ``a`` (n, n).

    Cyclic Jacobi: sweep the pairs (p, q), p < q, in row order, each rotation zeroing a[p, q]
    (the stable formulas of Rutishauser: t = sign(ϑ)/(|ϑ| + √(ϑ² + 1)), ϑ = (a_qq − a_pp)/2a_pq),
    until the off-diagonal part is below 10⁻³⁰ of the diagonal's or a sweep changes nothing;
    then sort the pairs by eigenvalue (ties by index). Every operation is in a fixed order.
    """
    n = a.shape[0]
    m = a.copy()
    v = np.zeros((n, n))
    for i in range(n):
        v[i, i] = 1.0
    for _ in range(max_sweeps):
        off = 0.0
        diag = 0.0
        for p in range(n):
            diag += m[p, p] * m[p, p]
            for q in range(p + 1, n):
                off += m[p, q] * m[p, q]
        if off <= 1e-30 * diag or off == 0.0:
            break
        rotated = False
        for p in range(n - 1):
            for q in range(p + 1, n):
                apq = m[p, q]
                if apq == 0.0:
                    continue
                app = m[p, p]
                aqq = m[q, q]
                vartheta = (aqq - app) / (2.0 * apq)
                t = 1.0 / (abs(vartheta) + math.sqrt(vartheta * vartheta + 1.0))
                if vartheta < 0.0:
                    t = -t
                c = 1.0 / math.sqrt(t * t + 1.0)
                s = t * c
                if s == 0.0:
                    continue
                rotated = True
                for k in range(n):  # columns p and q
                    mkp = m[k, p]
                    mkq = m[k, q]
                    m[k, p] = c * mkp - s * mkq
                    m[k, q] = s * mkp + c * mkq
                for k in range(n):  # rows p and q
                    mpk = m[p, k]
                    mqk = m[q, k]
                    m[p, k] = c * mpk - s * mqk
                    m[q, k] = s * mpk + c * mqk
                m[p, q] = 0.0
                m[q, p] = 0.0
                for k in range(n):
                    vkp = v[k, p]
                    vkq = v[k, q]
                    v[k, p] = c * vkp - s * vkq
                    v[k, q] = s * vkp + c * vkq
        if not rotated:
            break
    eig = np.empty(n)
    for i in range(n):
        eig[i] = m[i, i]
    order = np.argsort(eig, kind="mergesort")
    values = np.empty(n)
    vectors = np.empty((n, n))
    for j in range(n):
        values[j] = eig[order[j]]
        for i in range(n):
            vectors[i, j] = v[i, order[j]]
    return values, vectors


def _state(es) -> dict:
    """The JSON state every strategy saves: its distribution and paths, its generation."""
    return {
        "mean": es.mean.tolist(),
        "sigma": es.sigma,
        "C": es.C.tolist(),
        "p_sigma": es.p_sigma.tolist(),
        "p_c": es.p_c.tolist(),
        "generation": es.generation,
    }


def _rank(returns: np.ndarray, mu: int) -> np.ndarray:
    """The indices of the μ highest returns, best first (ties: the earlier candidate)."""
    return np.argsort(-np.asarray(returns, dtype=np.float64), kind="stable")[:mu].astype(np.int64)


# ---------------------------------------------------------------------------------------------
# Separable CMA-ES (steps 4–9 of the evolution module's docstring)
# ---------------------------------------------------------------------------------------------
class SepCMA:
    """The search distribution N(m, σ² diag C) and its evolution paths."""

    def __init__(self, mean: np.ndarray, sigma: float, lam: int, scales=None, mirrored=False):
        n = len(mean)
        self.n, self.lam, self.mirrored = n, lam, bool(mirrored)
        self.mu = lam // 2
        log_mu = portable.log(self.mu + 0.5)
        w = np.array([log_mu - portable.log(float(i)) for i in range(1, self.mu + 1)])
        self.weights = w / sum_in_order(w)
        self.mu_eff = 1.0 / portable.sum_sq(self.weights)
        mu_eff = self.mu_eff
        self.c_sigma = (mu_eff + 2.0) / (n + mu_eff + 5.0)
        self.d_sigma = (
            1.0 + 2.0 * max(0.0, math.sqrt((mu_eff - 1.0) / (n + 1.0)) - 1.0) + self.c_sigma
        )
        self.c_c = (4.0 + mu_eff / n) / (n + 4.0 + 2.0 * mu_eff / n)
        c_1 = 2.0 / ((n + 1.3) * (n + 1.3) + mu_eff)
        c_mu = min(
            1.0 - c_1, 2.0 * (mu_eff - 2.0 + 1.0 / mu_eff) / ((n + 2.0) * (n + 2.0) + mu_eff)
        )
        sep = (n + 2.0) / 3.0
        self.c_1 = min(1.0, sep * c_1)
        self.c_mu = min(1.0 - self.c_1, sep * c_mu)
        self.chi_n = math.sqrt(n) * (1.0 - 1.0 / (4.0 * n) + 1.0 / (21.0 * n * n))
        self.mean = np.array(mean, dtype=np.float64)
        self.sigma = float(sigma)
        d = np.ones(n) if scales is None else np.asarray(scales, dtype=np.float64)
        self.C = d * d
        self.p_sigma = np.zeros(n)
        self.p_c = np.zeros(n)
        self.generation = 0

    def ask(self, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
        """Step 1: z (λ, n) from ``rng`` and the candidates x = m + σ·√C∘z (mirrored: the
        second ⌊λ/2⌋ rows of z are the first ones negated)."""
        z = portable.standard_normal(rng, (self.lam, self.n))
        if self.mirrored:
            half = self.lam // 2
            z[half : 2 * half] = -z[:half]
        return z, self.mean + self.sigma * np.sqrt(self.C) * z

    def _paths(self, z_w: np.ndarray, y_w: np.ndarray) -> tuple[float, float]:
        """Steps 6–7 and the h_σ test: updates p_σ and p_c, returns (h_σ, ‖p_σ‖)."""
        cs = self.c_sigma
        self.p_sigma = (1.0 - cs) * self.p_sigma + math.sqrt(cs * (2.0 - cs) * self.mu_eff) * z_w
        self.generation += 1
        norm_ps = portable.norm(self.p_sigma)
        corr = math.sqrt(1.0 - portable.powi(1.0 - cs, 2 * self.generation))
        h_sigma = 1.0 if norm_ps / corr < (1.4 + 2.0 / (self.n + 1.0)) * self.chi_n else 0.0
        cc = self.c_c
        self.p_c = (1.0 - cc) * self.p_c + h_sigma * math.sqrt(cc * (2.0 - cc) * self.mu_eff) * y_w
        return h_sigma, norm_ps

    def _keep(self, h_sigma: float) -> float:
        cc = self.c_c
        return 1.0 - self.c_1 - self.c_mu + (1.0 - h_sigma) * self.c_1 * cc * (2.0 - cc)

    def _step_size(self, norm_ps: float) -> None:
        """Step 9."""
        self.sigma *= portable.exp((self.c_sigma / self.d_sigma) * (norm_ps / self.chi_n - 1.0))

    def tell(self, z: np.ndarray, returns: np.ndarray, thetas: np.ndarray | None = None) -> None:
        """Steps 4–9, from the z of :meth:`ask` and the candidates' returns (higher is better)."""
        order = _rank(returns, self.mu)
        d = np.sqrt(self.C)
        z = np.ascontiguousarray(z, dtype=np.float64)
        z_w = weighted_rows(self.weights, z, order)
        y_w = d * z_w
        self.mean = self.mean + self.sigma * y_w
        h_sigma, norm_ps = self._paths(z_w, y_w)
        rank_mu = weighted_squares(self.weights, z, order, d)
        self.C = self._keep(h_sigma) * self.C + self.c_1 * self.p_c * self.p_c + self.c_mu * rank_mu
        self._step_size(norm_ps)

    def state(self) -> dict:
        return _state(self)

    def restore(self, s: dict) -> None:
        self.mean = np.array(s["mean"], dtype=np.float64)
        self.sigma = float(s["sigma"])
        self.C = np.array(s["C"], dtype=np.float64)
        self.p_sigma = np.array(s["p_sigma"], dtype=np.float64)
        self.p_c = np.array(s["p_c"], dtype=np.float64)
        self.generation = int(s["generation"])


class FullCMA(SepCMA):
    """CMA-ES with the full covariance matrix (Hansen's tutorial, 2016; ``search="cma"``).

    Steps 1–9 of the evolution module's docstring with C an n × n matrix: x_k = m + σ·B·D·z_k
    (C = B·D²·Bᵀ), p_σ from C^(−1/2)·y_w = B·z_w, the rank-one and rank-μ updates with outer
    products, Hansen's default c_1 and c_μ (no separable factor). The correlations matter here:
    a quaternion weight times the steady lean into the wind is part of the trim, so it and the
    bias move together.
    """

    def __init__(self, mean: np.ndarray, sigma: float, lam: int, scales=None):
        super().__init__(mean, sigma, lam, None)
        n, mu_eff = self.n, self.mu_eff
        self.c_1 = 2.0 / ((n + 1.3) * (n + 1.3) + mu_eff)
        self.c_mu = min(
            1.0 - self.c_1, 2.0 * (mu_eff - 2.0 + 1.0 / mu_eff) / ((n + 2.0) * (n + 2.0) + mu_eff)
        )
        d = np.ones(n) if scales is None else np.asarray(scales, dtype=np.float64)
        self.C = np.diag(d * d)
        self._factors: tuple | None = None

    def _factor(self) -> tuple[np.ndarray, np.ndarray]:
        """B, D of C = B·D²·Bᵀ (by :func:`jacobi_eigh`; kept until C changes)."""
        if self._factors is None:
            eig, b = jacobi_eigh(np.ascontiguousarray(self.C))
            self._factors = (b, np.sqrt(np.maximum(eig, 1e-300)))
        return self._factors

    def ask(self, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
        z = portable.standard_normal(rng, (self.lam, self.n))
        b, d = self._factor()
        return z, self.mean + self.sigma * transform_rows(z, d, b)

    def tell(self, z: np.ndarray, returns: np.ndarray, thetas: np.ndarray | None = None) -> None:
        order = _rank(returns, self.mu)
        b, d = self._factor()
        z = np.ascontiguousarray(z, dtype=np.float64)
        y = transform_rows(z, d, b)
        y_w = weighted_rows(self.weights, y, order)
        z_w = weighted_rows(self.weights, z, order)
        self.mean = self.mean + self.sigma * y_w
        h_sigma, norm_ps = self._paths(portable.mat_vec(b, z_w), y_w)
        self.C = rank_mu_update(
            np.ascontiguousarray(self.C), self._keep(h_sigma), self.c_1, self.p_c, self.c_mu,
            self.weights, y, order,
        )  # fmt: skip
        self._factors = None
        self._step_size(norm_ps)

    def restore(self, s: dict) -> None:
        super().restore(s)
        self.C = np.array(s["C"], dtype=np.float64).reshape(self.n, self.n)
        self._factors = None


# ---------------------------------------------------------------------------------------------
# The 2009 winner's design (D27)
# ---------------------------------------------------------------------------------------------
class TinyGA:
    """The 2009 winner's design as far as it is published: a population seeded with baseline
    policies, elitism, and crossover and mutation restricted to tiny changes (``search="tiny-ga"``).

    Generation 0 is the seed population: the start θ₀ and λ − 1 copies of it, each with a tiny
    mutation (the "several baseline policies"). Every later generation keeps the ``elite`` best of
    the previous one unchanged (they fly again, so an elite's place is re-measured on new gusts
    every generation) and fills the rest with children: two parents by binary tournament on the
    last fitness, a tiny blend ``child = p₁ + u·(p₂ − p₁)``, u ~ U(0, ``blend``), then a tiny
    Gaussian mutation N(0, σ²) on every weight, σ = ``sigma`` (normalised-weight units, fixed).
    The interface is :class:`SepCMA`'s (``ask``/``tell``/``mean``/``state``); ``mean`` is the
    best individual of the last ranked generation (the seed θ₀ before any), ``C``, ``p_sigma``
    and ``p_c`` are constant placeholders.
    """

    def __init__(self, mean: np.ndarray, sigma: float, lam: int, elite: int, blend: float):
        if not 1 <= elite < lam:
            raise ValueError(f"ga_elite must be in [1, {lam - 1}] for λ = {lam}, got {elite}")
        n = len(mean)
        self.n, self.lam, self.elite, self.blend = n, lam, int(elite), float(blend)
        self.mean = np.array(mean, dtype=np.float64)
        self.sigma = float(sigma)
        self.C = np.ones(n)
        self.p_sigma = np.zeros(n)
        self.p_c = np.zeros(n)
        self.generation = 0
        self.population = np.repeat(self.mean[None, :], lam, 0)
        self.fitness = np.zeros(lam)

    def ask(self, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
        """The next generation (the seed population first); z is unused (zeros)."""
        lam, n = self.lam, self.n
        z = np.zeros((lam, n))
        if self.generation == 0:
            pop = self.population.copy()
            pop[1:] += self.sigma * portable.standard_normal(rng, (lam - 1, n))
            return z, pop
        order = np.argsort(-self.fitness, kind="stable")
        pop = np.empty((lam, n))
        pop[: self.elite] = self.population[order[: self.elite]]
        kids = lam - self.elite
        pairs = rng.integers(0, lam, size=(kids, 2, 2))
        f = self.fitness
        p1 = np.where(f[pairs[:, 0, 0]] >= f[pairs[:, 0, 1]], pairs[:, 0, 0], pairs[:, 0, 1])
        p2 = np.where(f[pairs[:, 1, 0]] >= f[pairs[:, 1, 1]], pairs[:, 1, 0], pairs[:, 1, 1])
        u = self.blend * rng.random((kids, 1))
        a, b = self.population[p1], self.population[p2]
        mutation = self.sigma * portable.standard_normal(rng, (kids, n))
        pop[self.elite :] = a + u * (b - a) + mutation
        return z, pop

    def tell(self, z: np.ndarray, returns: np.ndarray, thetas: np.ndarray | None = None) -> None:
        """Keep the generation just flown and its fitness; ``mean`` becomes its best."""
        self.population = np.array(thetas, dtype=np.float64)
        self.fitness = np.array(returns, dtype=np.float64)
        self.mean = self.population[int(np.argmax(self.fitness))].copy()
        self.generation += 1

    def state(self) -> dict:
        return {
            **_state(self),
            "population": self.population.tolist(),
            "fitness": self.fitness.tolist(),
        }

    def restore(self, s: dict) -> None:
        self.mean = np.array(s["mean"], dtype=np.float64)
        self.sigma = float(s["sigma"])
        self.generation = int(s["generation"])
        self.population = np.array(s["population"], dtype=np.float64).reshape(self.lam, self.n)
        self.fitness = np.array(s["fitness"], dtype=np.float64).reshape(self.lam)
