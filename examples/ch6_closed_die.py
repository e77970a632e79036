"""Thesis chapter 6: closed-die MPFEM of a packing of MCC granules.

The embedded default packing (27 irregular granules, 18.8 k tets, relative density 0.45 in a
2.7 x 2.7 x 2.8 mm box) is compacted in six rigid frictionless walls with zero lateral strain,
the particles being the thesis's Table 6-2 MCC (E = 1300 MPa, nu = 0.35, rho = 1480 kg/m³)
with the default hardening law ``THESIS_PARTICLE_HARDENING``, identified on the thesis's own
closed-die curve with this packing (the thesis's Fig. 6-1 is not tabulated):

    mpfem calibrate hardening --thesis --density-range 0.68,0.97 --config warm.toml --json --out mpfem-out/ident27

(re-identified on the session-7 compaction defaults, selective mass scaling on, contact scale
2.5, walls 5, the "active" narrow phase, warm-started from the previous table, ``warm.toml``'s
[material] hardening; each run ends at the target's last density, 0.964: 15 runs, 333 s on 2
loaded cores, rms misfit 0.43 %, max 0.67 %; docs/fit.md), Coulomb friction 0.2 between particles (Table 6-2), mass
scaling to 2e-7 s. Full mode does not repeat the identification: it runs the identified law
(the default) and the invented table the first identification started from
(``hardening.INITIAL_SHAPE``) to 0.97 and prints both against the thesis curve, with the
misfit the identification minimised.

Outputs (``mpfem-out/ch6_closed_die/``): the stress–density curve (``stress_density_ch6.png``,
in full mode with the thesis curve and the invented table's curve
and ``curve.csv``), the path in Kirchhoff stress space, the energies (``energies.png``), field
output for ParaView (``fields/fields.pvd``: displacement, velocity, von Mises, mean stress,
equivalent plastic strain, part id), ``compact.h5`` and ``summary.json``; the run summary is
printed.

Checks: the target relative density is reached (0.97, quick 0.55); energy balance error < 2 %;
no inverted element (minimum quality > 0); the axial stress rises with density; lateral stress
below axial; field files written; full mode also quasi-static (ALLKE/ALLIE < 5 % over the
second half); full mode also the thesis curve (max misfit of the default law <= 5 %, the
identification's acceptance). Measured with the table re-identified on the session-7 defaults
(nodal master stiffness, selective mass scaling on, contact scale 2.5, walls 5) on two shared
cores (load ~5, session 7): quick 17 s (1 451 steps), full 30 s (5 744 steps at the 2e-7 s
target) plus 30 s for the invented-law run, 34 CPU s in all; misfit against the thesis rms
0.43 %, max 0.71 % (to 0.97; the identification's own runs, to 0.964, 0.43 / 0.67 %). The
third table gave 0.50 / 0.78 % on the issue-15 defaults (contact 1.25, walls 2.5), the second
2.72 / 3.71 % there and 0.51 / 0.90 % before them (15 345 steps).
"""

from __future__ import annotations

import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _common import Report, pyplot, run_main  # noqa: E402

NAME = "ch6_closed_die"
#: relative density; full mode: the top of the range over which the law was identified on the
#: thesis curve (the default packing completes every path to 0.97, docs/compaction.md)
TARGET = {True: 0.55, False: 0.97}
#: Thesis target rows the law was identified on (the shipped Appendix's closed die, relative
#: density 0.686 -> 0.964; the last two, 0.979 and 1.006, lie beyond 0.97, the density to which
#: every path of the default packing is known to complete).
THESIS_RANGE = (0.68, 0.97)
FIELDS_EVERY = {True: 1000, False: 1000}  # steps
TOL = {"density": 0.002, "energy": 0.02, "ke_ie": 0.05}
SUMMARY_KEYS = ("status", "particles", "elements", "nodes", "steps", "dt", "dt_min", "added_mass_fraction",
                "energy_balance_error", "max_ke_ie_ratio", "max_penetration", "min_element_quality",
                "relative_density_initial", "relative_density_final", "axial_stress_final", "achieved_strain_ratio",
                "wall_s")


def main(quick: bool = False, out_dir: Path | str = Path("mpfem-out") / NAME) -> dict:
    from mpfem.compaction import CompactionSpec, CompactionTest
    from mpfem.compaction.cell import THESIS_PARTICLE_HARDENING

    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    target = TARGET[quick]
    rep = Report(f"ch6 closed die, default packing ({'quick' if quick else 'full'}, to relative density {target})")
    spec = CompactionSpec(path="closed-die", to_density=target, fields_every=FIELDS_EVERY[quick])
    rep.info(f"particle: E = {spec.E} MPa, nu = {spec.nu}, rho = {spec.density} t/mm^3, friction {spec.friction}, "
             f"hardening (eps_p, sigma_y MPa) {THESIS_PARTICLE_HARDENING}")
    t0 = time.perf_counter()
    res = CompactionTest(spec, out_dir=out_dir).run()
    wall = time.perf_counter() - t0
    s, m = res.summary, res.macro
    rep.info("run summary:")
    for k in SUMMARY_KEYS:
        if k in s:
            v = s[k]
            rep.info(f"  {k:26s} {v:.4g}" if isinstance(v, float) else f"  {k:26s} {v}")
    rep.info("  relative density   axial (MPa)   lateral (MPa)   T_h (MPa)   T_e (MPa)")
    rd = m["relative_density"]
    for level in np.linspace(rd[0], rd[-1], 7)[1:]:
        i = min(int(np.searchsorted(rd, level)), rd.size - 1)
        rep.info(f"  {rd[i]:16.3f}   {m['Sigma_a'][i]:11.2f}   {m['Sigma_r'][i]:13.2f}   {m['T_h'][i]:9.2f}   "
                 f"{m['T_e'][i]:9.2f}")

    rd_err = abs(s["relative_density_final"] - target)
    rep.check("density", s["status"] == "completed" and rd_err < TOL["density"],
              f"final relative density {s['relative_density_final']:.4f} (target {target}, |error| < {TOL['density']})")
    rep.check("energy", s["energy_balance_error"] < TOL["energy"],
              f"energy balance error {100 * s['energy_balance_error']:.3f} % (< {100 * TOL['energy']:.0f} %)")
    rep.check("elements", s["min_element_quality"] > 0.0,
              f"minimum element quality at the end {s['min_element_quality']:.3f} (> 0)")
    half = rd > rd[0] + 0.5 * (rd[-1] - rd[0])
    rising = bool(m["Sigma_a"][-1] > 0 and m["Sigma_a"][-1] > m["Sigma_a"][half][0])
    lateral_ok = bool(np.all(m["Sigma_r"][half] < m["Sigma_a"][half]))
    rep.check("curve", rising and lateral_ok,
              f"axial stress {m['Sigma_a'][half][0]:.2f} -> {m['Sigma_a'][-1]:.2f} MPa over the second half, lateral "
              f"below axial (final ratio {m['Sigma_r'][-1] / m['Sigma_a'][-1]:.3f})")
    pvd = out_dir / "fields" / "fields.pvd"
    vtus = sorted((out_dir / "fields").glob("*.vtu"))
    rep.check("fields", pvd.is_file() and len(vtus) >= 2, f"{pvd} with {len(vtus)} VTU files")
    if not quick:
        rep.check("quasi_static", s["max_ke_ie_ratio"] < TOL["ke_ie"],
                  f"ALLKE/ALLIE over the second half {100 * s['max_ke_ie_ratio']:.2f} % (< {100 * TOL['ke_ie']:.0f} %)")
    else:
        rep.info(f"ALLKE/ALLIE over the second half {100 * s['max_ke_ie_ratio']:.1f} % (not checked at low density: "
                 "the internal energy of a loose packing is small while the particles rearrange)")

    thesis = None if quick else thesis_comparison(rep, spec, m, out_dir)

    plt = pyplot()
    fig, axs = plt.subplots(1, 2, figsize=(10, 4))
    axs[0].plot(rd, m["Sigma_a"], label="axial" + ("" if quick else ", identified law (default)"))
    axs[0].plot(rd, m["Sigma_r"], label="lateral")
    if thesis is not None:
        axs[0].plot(thesis["target_rd_all"], thesis["target_all"], "ko", ms=4, mfc="none",
                    label="thesis Appendix (MPFEM), all rows")
        axs[0].plot(thesis["target_rd"], thesis["target"], "ko", ms=4, label="thesis rows fitted")
        axs[0].plot(thesis["invented_rd"], thesis["invented_axial"], "C3--", label="axial, old invented table")
    axs[0].set_xlabel("relative density")
    axs[0].set_ylabel("Cauchy stress (MPa)")
    axs[0].set_title("closed die, default packing (thesis Fig. 6-4)" if quick else
                     "closed die, default packing, against the thesis (Fig. 6-4)")
    axs[0].legend()
    e = res.result.history["energy"]
    t = res.result.history["time"]
    for k in ("ALLIE", "ALLPD", "ALLFD", "ALLKE", "ALLWK"):
        axs[1].plot(t * 1e3, e[k], label=k)
    axs[1].set_xlabel("time (ms)")
    axs[1].set_ylabel("energy (mJ)")
    axs[1].set_title(f"energies (balance error {100 * s['energy_balance_error']:.2f} %)")
    axs[1].legend(fontsize=7)
    fig.tight_layout()
    png = out_dir / "stress_density_ch6.png"
    fig.savefig(png, dpi=110)
    plt.close(fig)
    rep.info(f"outputs: {png}, {out_dir / 'curve.csv'}, {out_dir / 'summary.json'}, {pvd} (open in ParaView)")
    rep.figures.update({"relative_density_final": s["relative_density_final"], "target": target,
                        "energy_balance_error": s["energy_balance_error"], "max_ke_ie_ratio": s["max_ke_ie_ratio"],
                        "axial_stress_final": s["axial_stress_final"], "lateral_stress_final": float(m["Sigma_r"][-1]),
                        "min_element_quality": s["min_element_quality"], "steps": s["steps"], "wall_s": wall,
                        "fields": str(pvd), "vtu_files": len(vtus), "plot": str(png)})
    if thesis is not None:
        rep.figures["thesis"] = {k: thesis[k] for k in ("rms_identified", "max_identified", "rms_invented",
                                                         "max_invented", "curve")}
    return rep.result()


def thesis_comparison(rep: Report, spec, macro: dict, out_dir: Path) -> dict:
    """Full mode: the default job's axial stress (the identified law) and a run with the old
    invented table against the thesis's closed-die curve, as the misfit the identification
    minimised (``mpfem.compaction.hardening``: relative error, floored at REL_FLOOR of the
    largest stress)."""
    from dataclasses import replace

    from mpfem.compaction import CompactionTest
    from mpfem.compaction.cell import THESIS_PARTICLE_HARDENING
    # the invented table that was the default before the identification, and its starting shape
    from mpfem.compaction.hardening import INITIAL_SHAPE as INVENTED_HARDENING
    from mpfem.compaction.hardening import ACCEPT_MAX_REL_ERROR, REL_FLOOR, thesis_closed_die_target

    full = thesis_closed_die_target()
    target = full.within(*THESIS_RANGE)
    rep.info(f"identified law (the default): {THESIS_PARTICLE_HARDENING}")
    t0 = time.perf_counter()
    inv = CompactionTest(replace(spec, hardening=INVENTED_HARDENING, fields_every=0),
                         out_dir=out_dir / "invented_law").run()
    rep.info(f"old invented table {INVENTED_HARDENING}: {time.perf_counter() - t0:.0f} s")
    norm = target.normalisers(target.axial_stress)
    out = {"target_rd_all": full.relative_density, "target_all": full.axial_stress,
           "target_rd": target.relative_density, "target": target.axial_stress,
           "invented_rd": np.asarray(inv.macro["relative_density"]), "invented_axial": np.asarray(inv.macro["Sigma_a"])}
    fits = {"identified": np.interp(target.relative_density, macro["relative_density"], macro["Sigma_a"]),
            "invented": np.interp(target.relative_density, out["invented_rd"], out["invented_axial"])}
    rep.info("thesis closed die against mpfem (axial Cauchy stress, MPa; misfit as the identification's, "
             f"floor {REL_FLOOR:.0%} of the peak):")
    rep.info(f"  {'rel. density':>12s} {'thesis':>8s} {'identified':>10s} {'misfit':>7s} {'invented':>9s} {'misfit':>7s}")
    curve = []
    for i, r in enumerate(target.relative_density):
        e = {k: (f[i] - target.axial_stress[i]) / norm[i] for k, f in fits.items()}
        rep.info(f"  {r:12.4f} {target.axial_stress[i]:8.2f} {fits['identified'][i]:10.2f} {100 * e['identified']:+6.1f}% "
                 f"{fits['invented'][i]:9.2f} {100 * e['invented']:+6.1f}%")
        curve.append({"relative_density": float(r), "axial_stress_target": float(target.axial_stress[i]),
                      "axial_stress_identified": float(fits["identified"][i]),
                      "axial_stress_invented": float(fits["invented"][i])})
    for k, f in fits.items():
        r = (f - target.axial_stress) / norm
        out[f"rms_{k}"], out[f"max_{k}"] = float(np.sqrt(np.mean(r ** 2))), float(np.abs(r).max())
        rep.info(f"  {k} law: rms misfit {100 * out[f'rms_{k}']:.2f} %, max {100 * out[f'max_{k}']:.2f} %")
    rep.check("thesis_curve", out["max_identified"] <= ACCEPT_MAX_REL_ERROR,
              f"the default (identified) law follows the thesis's closed-die curve {THESIS_RANGE[0]}-"
              f"{THESIS_RANGE[1]}: max misfit {100 * out['max_identified']:.2f} % (<= the identification's "
              f"acceptance {100 * ACCEPT_MAX_REL_ERROR:.0f} %)")
    out["curve"] = curve
    return out


if __name__ == "__main__":
    run_main(main, NAME)
