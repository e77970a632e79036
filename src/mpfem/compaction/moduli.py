"""The tangent-moduli probe of a compact (``[[step]] probe = "moduli"``, ``mpfem compact --moduli``).

From the state at the end of the previous step the cell first holds its strains (the state
settles from the loading), then its Voigt strains (the diagonal Hencky strains, then the
engineering shears gamma_yz, gamma_zx, gamma_xy of the periodic cell) visit, in order,
E_s + h e_1, E_s - h e_1, E_s, E_s + h e_2, ... (h = ``probe_strain``, default 1e-4;
``programme.PROBE_STAGES``): each move is a smooth step over PROBE_RAMP_TRANSITS wave transits
of the cell, then a hold of PROBE_HOLD_TRANSITS transits. The stress of a stage is the mean of
the Voigt Cauchy stress (sigma_xx, sigma_yy, sigma_zz, sigma_yz, sigma_zx, sigma_xy) over the
second half of its hold. The tangent stiffness (MPa) is the central difference about the start
state,

    C_ij = d sigma_i / d eps_j = (sigma_i(+h e_j) - sigma_i(-h e_j)) / (2 h),

stress tension positive, eps_j Voigt with engineering shears (so C is symmetric for a
hyperelastic response). The wall cell's walls strain only normally: its C is the 3x3 normal
block, and ``G`` is null with the reason in ``shear``. The periodic cell shears (its cell
matrix H = (I + Gamma) diag(L), Gamma symmetric with Gamma_yz = gamma_yz / 2 ...: a pure shear,
no spin; compaction.periodic): its C is the 6x6 tangent. The probes run one after the other from relaxed states that return to
the start strains (an explicit run cannot go back in time); the +h and -h of one axis are the
same distance from the start, so their central difference is centred there.

Relaxation (the stated criterion): the hold's second half is split in two quarters; the stage
counts as relaxed when its mean stresses over the two quarters differ by less than
PROBE_RELAXED_FRACTION of the probe's stress change |sigma(+h) - sigma(-h)| (largest component);
``relaxation`` reports the worst ratio and a warning names a probe that fails it.

Quasi-static holds (``ProbeDamping``): during each stage's hold, and only then, the nodes are
brought to rest. The cell and the walls stand still during a hold, so v is the motion relative
to them. The ramps and every other step run undamped; the energy taken is booked as ALLVD (the
solver's viscous dissipation) and the summary gives ``probe_damping`` (``dissipation`` mJ,
``resets``). Neither scheme biases the relaxed stress (both act on the motion only).

- The wall cell: kinetic damping (the dynamic relaxation of Abaqus's and LS-DYNA's quasi-static
  solutions, with Underwood's restart). The on-step kinetic energy KE(t) = sum m |v(t - dt/2)
  + dt/2 f / m|^2 / 2 (the solver's ALLKE) is followed from increment to increment and, when it
  falls (a peak has passed), every node is stopped: v(t - dt/2) = -dt/2 f / m, so the on-step
  velocity is zero and the motion restarts from rest, v(t + dt/2) = dt/2 f / m (a step
  x += dt^2 f / (2 m), stable within the central-difference bound dt omega <= 2; stopping
  v(t - dt/2) itself makes it dt^2 f / m, unstable for dt omega > sqrt 2 when resets follow each
  other: it blew up, measured). A mode that dominates the motion loses its energy at its first
  peak, a quarter of its period, whatever its frequency: the slow mode of a particle between the
  walls is not slowed down, as mass-proportional damping slows every mode slower than alpha / 2
  (it relaxes as exp(-omega^2 t / alpha); the one-sphere wall cell at mesh 0.15 kept 4.8 % of
  its x probe's change in the hold's second half with it, 6.5e-7 with kinetic damping).
- The periodic cell: mass-proportional damping f = -alpha m v (Rayleigh's alpha term: Abaqus's
  ``*DAMPING, ALPHA``, LS-DYNA's ``*DAMPING_GLOBAL``). An underdamped mode's amplitude decays as
  exp(-alpha t / 2) whatever its frequency; alpha = 4 ln(1 / PROBE_DAMPING_DECAY) / T_hold makes
  it fall by PROBE_DAMPING_DECAY over the first half of the hold; ``damping`` in ``moduli``
  gives alpha (1/s). Kinetic damping fails there (measured, one sphere at mesh 0.15): the
  periodic contact keeps a high-frequency motion alive (its energy balance drifts by ~10 % of
  the work over the loading already), whose kinetic-energy peaks reset the cell every ~3
  increments, so the slow modes (the frictionless sphere's shear and rotation) stall
  (relaxation 37 %) and the booked resets drive the balance error past the solver's 50 % stop.

The compliance S = C_sym^-1 of the symmetric part gives the orthotropic constants E_i = 1 / S_ii
and nu_ij = -S_ji / S_ii (i, j normal; the lateral contraction eps_j = -nu_ij sigma_i / E_i),
and, in the 6x6 case, G_23 = 1 / S_44, G_13 = 1 / S_55, G_12 = 1 / S_66 (apparent constants
in the cell's axes: a compact whose axes are not the cell's has normal-shear terms in C too);
``anisotropy`` is E_max / E_min, ``shear_anisotropy`` G_max / G_min; ``asymmetry``
|C - C^T| / |C| (Frobenius norms).
"""

from __future__ import annotations

import math

import numba as nb
import numpy as np

from mpfem.compaction.programme import PROBE_NORMAL_STAGES, PROBE_STAGES
from mpfem.contact.term_state import CheckpointedTerm
from mpfem.solver._kernels import on_step_kinetic_energy

#: A probe stage counts as relaxed when the mean stress of the two last quarters of its hold
#: differ by less than this fraction of the probe's stress change (module docstring).
PROBE_RELAXED_FRACTION = 0.02
#: The Voigt components' names, in messages.
VOIGT = ("xx", "yy", "zz", "yz", "zx", "xy")
#: The periodic cell's holds' mass-proportional damping makes an underdamped mode's amplitude
#: fall by this factor over the first half of a hold (module docstring): three decades, below
#: the 2 % relaxation criterion with room.
PROBE_DAMPING_DECAY = 1.0e-3


def probe_damping_alpha(hold: float) -> float:
    """Mass-proportional damping coefficient alpha (1/s) of the periodic cell's holds, for a
    hold of ``hold`` s (module docstring)."""
    return 4.0 * math.log(1.0 / PROBE_DAMPING_DECAY) / hold


def probe_hold(seg) -> float:
    """The hold time (s) of one stage of a probe segment."""
    return seg.duration / seg.stages - seg.ramp
class ProbeDamping(CheckpointedTerm):
    """Kinetic damping during the holds of a moduli probe, nothing elsewhere (module docstring):
    when the on-step kinetic energy passes a peak every node is stopped; the energy so removed is
    ALLVD (mJ)."""

    name = "probe_damping"
    kind = "damping"
    CHECKPOINT_STATE = ("dissipated", "ke_last", "resets")

    def __init__(self, programme):
        self.programme = programme
        self.dissipated = 0.0
        self.ke_last = 0.0
        self.resets = 0
        self.mass = self.inv_mass = None

    def bind(self, model) -> None:
        self.mass, self.inv_mass = model.masses.mass, model.masses.inv_mass

    def stable_dt(self, model) -> float:
        # a reset leaves v(t + dt/2) = dt/2 f / m: the step x += dt^2 f / (2 m) of a restart is
        # stable within the central-difference bound dt omega <= 2 (module docstring)
        return math.inf

    def in_hold(self, t: float) -> bool:
        """Whether t lies in the hold of a probe stage."""
        prog = self.programme
        seg = prog.current
        return prog.finished_at is None and seg.stop == "probe" and seg.probe_stage(t)[1] >= 0.0

    def apply(self, model, state) -> None:
        if not self.in_hold(state.t):
            self.ke_last = 0.0  # outside a hold: the next hold starts its own peak search
            return
        if self.programme.probe_shear:  # the periodic cell: mass-proportional damping (module docstring)
            alpha = probe_damping_alpha(probe_hold(self.programme.current))
            self.dissipated += alpha * state.dt * mass_damping(state.force, state.v, self.mass, alpha)
            return
        ke = on_step_kinetic_energy(self.mass, state.v, state.force, self.inv_mass, 0.5 * state.dt)
        if ke < self.ke_last:  # the peak has passed: stop every node, the energy is dissipated
            stop_nodes(state.v, state.force, self.inv_mass, 0.5 * state.dt)
            self.dissipated += ke
            self.resets += 1
            ke = 0.0
        self.ke_last = ke

    def energies(self) -> dict:
        return {"ALLVD": self.dissipated}

    def record(self) -> dict:
        return {}

    def summary(self) -> dict:
        return {"dissipation": self.dissipated, "resets": self.resets}


@nb.njit(cache=True)
def mass_damping(force, v, mass, alpha):
    """force -= alpha m v (N; m t, v mm/s, alpha 1/s); returns sum m v.v (t mm^2/s^2 = mJ),
    so that alpha dt times it is the energy the damping took over an increment dt (mJ)."""
    total = 0.0
    for a in range(v.shape[0]):
        vv = 0.0
        for i in range(3):
            force[a, i] -= alpha * mass[a] * v[a, i]
            vv += v[a, i] * v[a, i]
        total += mass[a] * vv
    return total


@nb.njit(cache=True)
def stop_nodes(v, force, inv_mass, half_dt):
    """Stop every node at t: v(t - dt/2) = -dt/2 f / m (f the complete force at t, N; m t; v
    mm/s), so the on-step velocity v(t - dt/2) + dt/2 f / m is zero and the next half step starts
    from v(t + dt/2) = dt/2 f / m (module docstring)."""
    for a in range(v.shape[0]):
        for i in range(3):
            v[a, i] = -half_dt * force[a, i] * inv_mass[a]


def stage_stresses(seg) -> tuple[np.ndarray, np.ndarray]:
    """((stages, 6) mean compressive-positive Voigt stress of each stage over the hold's second
    half, (stages, 6) the difference of its two quarters' means), MPa."""
    mean, drift = [], []
    for a, na, b, nb in seg.probe:
        a, b = np.asarray(a) / max(na, 1), np.asarray(b) / max(nb, 1)
        mean.append((a * na + b * nb) / max(na + nb, 1) if na + nb else np.full(a.size, np.nan))
        drift.append(b - a if na and nb else np.full(a.size, np.nan))
    return np.array(mean), np.array(drift)


def moduli(seg, warnings: list | None = None) -> dict:
    """The summary key ``moduli`` of a finished probe segment (module docstring)."""
    h = float(seg.target)
    mean, drift = stage_stresses(seg)
    n = 6 if seg.stages > PROBE_NORMAL_STAGES else 3  # the periodic cell shears, the walls do not
    mean, drift = mean[:, :n], drift[:, :n]
    C = np.zeros((n, n))
    relax = 0.0
    for j in range(n):
        plus = next(k for k, (a, ax) in enumerate(PROBE_STAGES) if ax == j and a > 0)
        minus = next(k for k, (a, ax) in enumerate(PROBE_STAGES) if ax == j and a < 0)
        change = mean[plus] - mean[minus]
        C[:, j] = -change / (2.0 * h)  # compressive-positive stress -> tension positive
        scale = float(np.max(np.abs(change)))
        ratio = float(np.max(np.abs(np.concatenate([drift[plus], drift[minus]])))) / scale if scale > 0 else np.inf
        relax = max(relax, ratio)
        if warnings is not None and not ratio < PROBE_RELAXED_FRACTION:
            warnings.append(f"moduli probe of {VOIGT[j]}: the stress still moved by {ratio:.2%} of the probe's "
                            f"change during its hold (criterion {PROBE_RELAXED_FRACTION:.0%}): not relaxed")
    out = {"C": C.tolist(), **orthotropic(C), "probe_strain": h, "relaxation": relax,
           "damping": probe_damping_alpha(probe_hold(seg)) if n == 6 else "kinetic",
           "start_stress": (-mean[0]).tolist()}
    if n == 3:
        out["shear"] = "not available: the wall cell strains only normally (3x3 normal block)"
    return out


def orthotropic(C: np.ndarray) -> dict:
    """asymmetry, E (3), nu ("12", "13", ..., six), G ({"23", "13", "12"}; None for a 3x3
    normal block), anisotropy E_max / E_min and shear_anisotropy G_max / G_min of a 3x3 normal
    block or a 6x6 Voigt stiffness (MPa; module docstring)."""
    C = np.asarray(C, dtype=np.float64)
    asym = float(np.linalg.norm(C - C.T) / np.linalg.norm(C))
    try:
        S = np.linalg.inv(0.5 * (C + C.T))
    except np.linalg.LinAlgError:
        return {"asymmetry": asym, "E": None, "nu": None, "G": None, "anisotropy": None, "shear_anisotropy": None}
    E = 1.0 / np.diag(S)[:3]
    nu = {f"{i + 1}{j + 1}": float(-S[j, i] * E[i]) for i in range(3) for j in range(3) if i != j}
    G = None if C.shape[0] == 3 else {"23": float(1.0 / S[3, 3]), "13": float(1.0 / S[4, 4]), "12": float(1.0 / S[5, 5])}
    g = None if G is None else np.array(list(G.values()))
    return {"asymmetry": asym, "E": E.tolist(), "nu": nu, "G": G,
            "anisotropy": float(E.max() / E.min()) if E.min() > 0 else None,
            "shear_anisotropy": float(g.max() / g.min()) if g is not None and g.min() > 0 else None}
