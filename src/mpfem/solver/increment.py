"""The stable increment of the whole mesh: a running estimate of its highest frequency.

The element bound L / c_d (shortest altitude over the dilatational wave speed, per element)
is neither safe nor tight for tetrahedra: against the critical increment 2 / sqrt(lambda_max)
of the assembled lumped-mass operator M^-1 K it is 1.12x on a structured (Kuhn) cube and 0.49x
on a gmsh cube. As Abaqus/Explicit's global estimator does, the solver instead estimates
lambda_max(M^-1 K) of the whole model with the current geometry and the elastic tangent (an
upper bound of the elasto-plastic one), by Lanczos iterations on the symmetric
A = M^-1/2 K M^-1/2 with a matrix-free product (``_kernels.tangent_product`` and friends)::

    T_k = tridiag(beta, alpha, beta)   (k Lanczos steps from a start vector q_1)
    theta = lambda_max(T_k) <= lambda_max(A),  r = beta_{k+1} |s_k|  (s the Ritz vector of T_k)
    lambda_est = theta + r             (a Ritz value is within r of an eigenvalue of A)

iterated until r <= LANCZOS_TOLERANCE theta. The increment allowed is then

    dt = min(2 / sqrt(lambda_est) * min(1, dt_el / dt_el,est) * (sqrt(1 + b1^2) - b1),
             ELEMENT_BOUND_GUARD * dt_el)

with dt_el the element bound now and dt_el,est its value at the estimate (between estimates
the global value follows the element bound down, never up), b1 the linear bulk viscosity.
The estimate is repeated every ESTIMATE_EVERY steps, and at once when the element bound has
moved by more than REESTIMATE_FRACTION since the last estimate; each repeat starts from the
last Ritz vector (with some random vector mixed in), so it converges in a few iterations. All reductions are serial and the
products are element- then node-parallel: the same bits on any thread count; the estimate and
the Ritz vector live in the State, so a resumed run repeats them bit for bit.
"""

from __future__ import annotations

import math

import numpy as np

from mpfem.solver import _kernels as kernels

#: Steps between two estimates of lambda_max (a repeat costs a few stiffness products, each
#: cheaper than one step; measured overhead in docs/formulations.md).
ESTIMATE_EVERY = 500
#: Re-estimate at once when the element bound has moved by more than this fraction.
REESTIMATE_FRACTION = 0.05
#: Stop the Lanczos iterations when the residual bound r is below this fraction of theta
#: (then lambda_est overestimates lambda_max by at most 1 %, dt is at most 0.5 % short).
LANCZOS_TOLERANCE = 0.01
#: Most Lanczos iterations per estimate (a cold start on the test meshes needs 20-40).
LANCZOS_MAX_ITERATIONS = 80
#: The global increment never exceeds this multiple of the element bound: a guard against a
#: failed estimate (measured for nu = 0.49: 0.89x on a Kuhn cube of tet4, 2.3x on a gmsh
#: sphere of tet4, 4.2x on the same sphere of tet4-anp, whose nodal pressure softens the
#: volumetric modes that the element bound assumes).
ELEMENT_BOUND_GUARD = 5.0
#: Seed of the (deterministic) start vectors.
START_SEED = 20261215
#: A repeat starts from the last Ritz vector plus this fraction (in norm) of a fresh random
#: vector: the Ritz vector alone may hold almost nothing of a new top mode (compression
#: elsewhere), and Lanczos would then converge to the old one (measured: 3.5 % overshoot).
RESTART_NOISE = 0.5
#: Fewest Lanczos iterations of an estimate, whatever the residual says.
LANCZOS_MIN_ITERATIONS = 8


def new_estimate(n_nodes: int) -> tuple[np.ndarray, np.ndarray]:
    """(estimate, ritz) arrays of a new State: estimate = [2 / sqrt(lambda_est) (s), element
    bound at that estimate (s), step of the estimate, number of estimates]; ritz (n, 3) the
    start vector of the next estimate."""
    rng = np.random.default_rng(START_SEED)
    return np.array([math.inf, math.inf, -1.0, 0.0]), rng.standard_normal((n_nodes, 3))


class TangentOperator:
    """y = M^-1/2 K_t M^-1/2 q for the current positions x (the matrix-free product)."""

    def __init__(self, model, x):
        self.model, self.x = model, x
        n, m = model.n_nodes, model.n_elements
        self.inv_sqrt_m = (1.0 / np.sqrt(model.masses.mass))[:, None]
        self.fe = np.zeros((m, 4, 3))
        self.dv = np.zeros(m)
        self.dp = np.zeros(n)
        self.coef = np.zeros(n)
        self.out = np.zeros((n, 3))
        if any(g.nodal_pressure for g in model.groups):
            vol = np.zeros(m)
            for g in model.groups:
                if g.nodal_pressure:
                    kernels.element_volumes(g.elem_start, g.elem_stop, model.geometry.tets, x, vol)
                    top = model.topology
                    kernels.nodal_tangent_coefficients(g.node_start, g.node_stop, top.node_ptr, top.node_elems, vol,
                                                       top.node_volume0, top.node_K, self.coef)

    def stiffness(self, u: np.ndarray) -> np.ndarray:
        """K_t u (N) for nodal displacements u (n, 3), mm; returns an internal buffer."""
        md, x = self.model, self.x
        geo, tab, top = md.geometry, md.tables, md.topology
        for g in md.groups:
            p_source = 1 if g.nodal_pressure else 0
            kernels.tangent_product(g.elem_start, g.elem_stop, geo.tets, x, geo.volume0, tab.elem_mat, tab.mat_K,
                                    tab.mat_mu, p_source, u, self.dv, self.fe)
            if g.nodal_pressure:
                kernels.nodal_tangent_pressure(g.node_start, g.node_stop, top.node_ptr, top.node_elems, self.dv,
                                               self.coef, self.dp)
                kernels.add_nodal_tangent(g.elem_start, g.elem_stop, geo.tets, x, self.dp, self.fe)
        kernels.gather_nodes(top.node_ptr, top.node_slots, self.fe, self.out)
        return self.out

    def __call__(self, q: np.ndarray) -> np.ndarray:
        return self.stiffness(q * self.inv_sqrt_m) * self.inv_sqrt_m


def lanczos_lambda_max(op, start: np.ndarray, tol: float = LANCZOS_TOLERANCE,
                       max_iter: int = LANCZOS_MAX_ITERATIONS) -> tuple[float, float, np.ndarray, int]:
    """(lambda_est = theta + r, theta, Ritz vector (n, 3), iterations) of the symmetric ``op``
    (see the module docstring); ``start`` is not modified."""
    q = start / math.sqrt(kernels.serial_dot(start, start))
    q_prev = np.zeros_like(q)
    basis, alpha, beta = [], [], []
    b = 0.0
    theta, r, s = 0.0, math.inf, np.ones(1)
    for j in range(max_iter):
        basis.append(q)
        w = op(q) - b * q_prev
        a = kernels.serial_dot(w, q)
        w -= a * q
        b = math.sqrt(kernels.serial_dot(w, w))
        alpha.append(a)
        T = np.diag(alpha) + np.diag(beta, 1) + np.diag(beta, -1)
        vals, vecs = np.linalg.eigh(T)
        theta, s = float(vals[-1]), vecs[:, -1]
        r = b * abs(float(s[-1]))
        if (r <= tol * theta and j + 1 >= LANCZOS_MIN_ITERATIONS) or b == 0.0:
            break
        beta.append(b)
        q_prev, q = q, w / b
    ritz = np.zeros_like(start)
    for c, v in zip(s, basis):
        ritz += c * v
    return theta + r, theta, ritz, j + 1


def global_increment(model, x, start: np.ndarray) -> tuple[float, np.ndarray, int]:
    """(2 / sqrt(lambda_est) (s), Ritz vector, iterations) of the model at positions x."""
    lam, _, ritz, its = lanczos_lambda_max(TangentOperator(model, x), start)
    return (2.0 / math.sqrt(lam) if lam > 0.0 else math.inf), ritz, its


def damping_factor(b1: float) -> float:
    """Reduction of the critical increment by the linear bulk viscosity (fraction b1 of
    critical damping in the highest mode): sqrt(1 + b1^2) - b1."""
    return math.sqrt(1.0 + b1 * b1) - b1


def stable_increment(model, state, dt_el: float) -> float:
    """The increment the elements allow at ``state`` (s): the global estimate, refreshed when
    due (updates ``state.estimate`` and ``state.ritz``), guarded by the element bound dt_el."""
    est = state.estimate
    due = est[3] == 0 or state.step - est[2] >= ESTIMATE_EVERY or abs(dt_el / est[1] - 1.0) > REESTIMATE_FRACTION
    if due:
        start = state.ritz
        if est[3] > 0:
            noise = np.random.default_rng((START_SEED, int(est[3]))).standard_normal(start.shape)
            start = start / math.sqrt(kernels.serial_dot(start, start)) + RESTART_NOISE * noise / math.sqrt(
                kernels.serial_dot(noise, noise))
        dt_g, ritz, _ = global_increment(model, state.x, start)
        state.ritz[:] = ritz
        est[0], est[1], est[2], est[3] = dt_g, dt_el, state.step, est[3] + 1
    dt_global = est[0] * min(1.0, dt_el / est[1]) * damping_factor(model.bulk_viscosity[0])
    return min(dt_global, ELEMENT_BOUND_GUARD * dt_el)
