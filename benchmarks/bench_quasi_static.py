"""Where the kinetic energy of a compaction run is, and whether the run is quasi-static.

Runs one compaction (walls cell, closed die by default) with the shipped defaults and, at every
history row, splits the kinetic energy sum_a m_a |v_a|^2 / 2 (current masses, the half-step
velocities) into

- ``affine``: the energy of the homogeneous motion the walls impose, v_i(x) = vhi_i (x_i - lo_i)
  / (hi_i - lo_i) + vlo_i (hi_i - x_i) / (hi_i - lo_i) per axis (lo, hi the wall positions): a
  perfectly quasi-static compaction has it too, (1/6) M v^2 for a uniform column under a punch at
  speed v (``column``, M the current total mass, the analytic reference);
- ``fluctuation``: sum_a m_a |v_a - v_aff(x_a)|^2 / 2, the motion relative to it (waves,
  rearrangement, ringing on the springs), the part that says the run is not quasi-static;
- ``on_added``: the part of the total carried by the mass that contact-aware selective mass
  scaling added (sum (m_a - m0_a) |v_a|^2 / 2).

The affine field is ``mpfem.compaction.quasi_static.affine_velocity``, whose split every
six-wall run's summary reports (``max_affine_ke_ie_ratio``, ``max_fluctuation_ke_ie_ratio``);
this benchmark adds the analytic column, the share on the contact mass and the stresses.
It prints (JSON) the summary's ALLKE/ALLIE (max over the second half), the same maximum for the
affine and fluctuation parts, their shares of the kinetic energy in the second half, the added
mass, the steps and Sigma_a at rho 0.6 / 0.7 / 0.8 / 0.85. ``--time-factor F`` multiplies the
default loading time (the quasi-static test: Sigma_a should not move when the loading is slower);
``--count-contact-mass`` / ``--no-count-contact-mass`` take the loading-time rule with or
without the expected contact mass in the transit (compaction.programme
COUNT_CONTACT_MASS_IN_TRANSIT; default the shipped rule).

    python benchmarks/bench_quasi_static.py [--packing DIR] [--time-factor 2] [--count-contact-mass]
                                            [--out FILE.json]
"""

from __future__ import annotations

import argparse
import json
import time

import numpy as np

#: Relative densities at which the axial stress is compared (the accuracy check's).
DENSITIES = (0.6, 0.7, 0.8, 0.85)


class EnergySplit:
    """The progress callback: one row of kinetic-energy parts per history output."""

    def __init__(self):
        self.sim = None
        self.rows = []

    def __call__(self, test, state, energies) -> None:
        from mpfem.compaction.quasi_static import affine_velocity

        sim = self.sim
        m = sim.model.masses.mass
        cms = next((t for t in sim.terms if t.name == "contact_mass"), None)
        m0 = cms.mass0 if cms is not None else m
        v_aff, speed = affine_velocity(sim.terms[:6], state)
        v_top = speed[test.spec.axial_axis]
        v2 = np.einsum("ij,ij->i", state.v, state.v)
        dv = state.v - v_aff
        d2 = np.einsum("ij,ij->i", dv, dv)
        a2 = np.einsum("ij,ij->i", v_aff, v_aff)
        self.rows.append({
            "t": float(state.t), "step": int(state.step),
            "ALLKE": float(energies["ALLKE"]), "ALLIE": float(energies["ALLIE"]),
            "ke": 0.5 * float(m @ v2), "affine": 0.5 * float(m @ a2), "fluctuation": 0.5 * float(m @ d2),
            "column": float(m.sum()) * v_top**2 / 6.0, "on_added": 0.5 * float((m - m0) @ v2),
            "fluct_on_added": 0.5 * float((m - m0) @ d2),
        })


def run(packing: str | None, time_factor: float, threads: int | None, count_contact_mass: bool | None = None) -> dict:
    """``count_contact_mass``: the loading-time rule with (True) or without (False) the expected
    contact mass in the transit; None: the shipped rule (COUNT_CONTACT_MASS_IN_TRANSIT)."""
    import math

    from mpfem.compaction.cell import CompactionSpec, CompactionTest

    spec = CompactionSpec(packing=packing, to_density=0.85, threads=threads)
    probe = CompactionTest(spec)
    rule = probe.time_per_volume_strain(count_contact_mass)
    if time_factor != 1.0 or count_contact_mass is not None:
        spec = CompactionSpec(packing=packing, to_density=0.85, threads=threads,
                              duration=time_factor * rule * math.log(0.85 / probe.rd0))
    split = EnergySplit()
    test = CompactionTest(spec, progress=split)
    build = test.simulation

    def keep():
        split.sim = build()
        return split.sim

    test.simulation = keep
    t0 = time.process_time()
    res = test.run()
    cpu = time.process_time() - t0
    s = res.summary
    rows = split.rows
    t = np.array([r["t"] for r in rows])
    second = t >= 0.5 * t[-1]
    ie = np.array([r["ALLIE"] for r in rows])[second]
    part = {k: np.array([r[k] for r in rows])[second] for k in ("ke", "affine", "fluctuation", "column", "on_added",
                                                                   "fluct_on_added")}
    ok = ie > 0
    rho, sigma = res.macro["relative_density"], res.macro["Sigma_a"]
    return {
        "packing": packing or "default", "time_factor": time_factor, "elements": s["elements"],
        "steps": s["steps"], "time": s["time"], "cpu_s": cpu, "loading_time_rule": probe.loading_time_rule,
        "added_mass_fraction": s["added_mass_fraction"], "contact_added_mass_max": s.get("contact_added_mass_max"),
        "max_ke_ie_ratio": s["max_ke_ie_ratio"],
        "max_ke_ie_half_step": float(np.max(part["ke"][ok] / ie[ok])),
        "max_affine_ie": float(np.max(part["affine"][ok] / ie[ok])),
        "max_column_ie": float(np.max(part["column"][ok] / ie[ok])),
        "max_fluctuation_ie": float(np.max(part["fluctuation"][ok] / ie[ok])),
        "share_affine_2nd_half": float(part["affine"].sum() / part["ke"].sum()),
        "share_fluctuation_2nd_half": float(part["fluctuation"].sum() / part["ke"].sum()),
        "share_on_added_2nd_half": float(part["on_added"].sum() / part["ke"].sum()),
        "share_fluct_on_added_2nd_half": float(part["fluct_on_added"].sum() / max(part["fluctuation"].sum(), 1e-300)),
        "affine_over_column_2nd_half": float(part["affine"].sum() / part["column"].sum()),
        "sigma_a_at": {f"{d:g}": float(np.interp(d, rho, sigma)) for d in DENSITIES if rho.max() >= d},
        "rows": rows,
    }


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--packing", help="packing folder (default: the embedded default packing)")
    p.add_argument("--time-factor", type=float, default=1.0, help="times the default loading time")
    p.add_argument("--threads", type=int, default=1)
    p.add_argument("--count-contact-mass", action=argparse.BooleanOptionalAction, default=None,
                   help="the loading-time rule with or without the expected contact mass (default: the shipped rule)")
    p.add_argument("--out", help="write the result (with the per-row energies) to this JSON file")
    a = p.parse_args()
    out = run(a.packing, a.time_factor, a.threads, a.count_contact_mass)
    if a.out:
        with open(a.out, "w") as f:
            json.dump(out, f, indent=1)
    print(json.dumps({k: v for k, v in out.items() if k != "rows"}, indent=1))


if __name__ == "__main__":
    main()
