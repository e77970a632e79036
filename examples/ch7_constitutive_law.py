"""Thesis chapter 7: the Cocks–Sinka complementary-work ellipse, on the thesis's data and on a
campaign mpfem runs itself.

1. The thesis's Appendix (``thesis_appendix_kirchhoff.csv``: 7 paths x 11 levels of Ω̄, Kirchhoff
   T_e, T_h) is fitted freely and with the closed-die constraint R = 1.2 (the corrected eq. 7-5),
   and the printed parameter set is evaluated on the same data. The file is looked for in
   ``$MPFEM_SHARED_DATA`` and in ``../shared/data`` next to the repository; without it this part
   is skipped with a note.
2. A campaign: a generated packing of 8 coarse granules (quick) or the embedded 27-granule default
   packing (full) compacted along the 7 thesis paths (to relative density 0.8 quick, 0.97 full)
   with the Table 6-2 particle and the default hardening law (identified on the thesis's
   closed-die curve, ``mpfem calibrate hardening --thesis``; docs/fit.md), the
   equal-complementary-work table mpfem writes (``cwd_table.csv``, the Appendix layout) and the
   same fits on it. Its levels are the thesis levels the runs reach (quick: every run; full: any
   run), or four levels below the smallest final Ω̄ when they reach fewer than three. Full mode
   reuses a path whose folder holds a finished run of the same spec (``mpfem campaign --to-density
   0.97 --out mpfem-out/ch7_constitutive_law/campaign`` makes them, 2 at a time).
4. Full mode, the prediction: per path and Appendix level, relative density and T_e, T_h of
   mpfem against the Appendix (``prediction.csv``; closed die is the calibration, the other six
   are predictions), and both free Cocks–Sinka fits' contours on one figure
   (``cocks_sinka_thesis_vs_mpfem.png``, Fig. 7-3 style).
3. Fig. 7-3 (contours and data in (T_h, T_e)) and Fig. 7-4 (A, B, C against Ω̄ with per-level
   free ellipses) for both data sets, and the parameters side by side.

Checks: free fit of the thesis data RMS radial error < 5 % (documented 1.43 %), the constrained
fit holds R = 1.2 to 1e-6, the printed set is far worse (> 20 %, documented 59 %); the campaign
table has every path at three levels or more, every run completed with energy balance < 2 %, and
its fit RMS radial error < 10 % with semi-axes A, B below five times the largest stress of the
data at the highest level (a non-degenerate ellipse; the fit is started from the default, the
printed set and the thesis-data fit, and the best bounded one is kept). Outputs in ``mpfem-out/ch7_constitutive_law/``.
"""

from __future__ import annotations

import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _common import Report, pyplot, run_main, shared_data_file  # noqa: E402

NAME = "ch7_constitutive_law"
THESIS_PATH_NAMES = ("SR -1/6", "closed-die", "SR 1/6", "SR 1/3", "SR 1/2", "SR 2/3", "iso")
#: Coarse granules in quick mode (icosphere level 1, 80 facets, ~80 tets each: ~2 s per path);
#: all seven paths, so that each contour has more points than a free ellipse has parameters.
CAMPAIGN = {
    True: {"n": 8, "subdivisions": 1, "paths": THESIS_PATH_NAMES, "to_density": 0.8},
    # None: the embedded default packing, to the density it reaches (docs/compaction.md: every
    # path completes to 0.97), at the Appendix's levels, for the prediction table
    False: {"n": None, "paths": THESIS_PATH_NAMES, "to_density": 0.97, "thesis_levels": True},
}
#: The path whose die curve identified the hardening law (a fit, not a prediction).
CALIBRATION_PATH = "Closed die"
BOUND_FACTOR = 5.0  # a fitted semi-axis beyond this many times the data's largest stress is degenerate
CLOSED_DIE_RATIO = 1.2  # thesis §7.2 (Cauchy radial/axial 1/3)
TOL = {"thesis_rms": 0.05, "printed_rms": 0.20, "constraint": 1e-6, "campaign_rms": 0.10, "energy": 0.02}


def run_campaign(out: Path, cfg: dict, rep: Report) -> tuple[Path, dict]:
    """Generate and mesh the packing (``cfg["n"]`` granules; None: the embedded default packing), run
    each path with ``mpfem.compaction.campaign.run_path`` (one after the other: the machine is
    shared), write ``cwd_table.csv`` with ``write_table``."""
    from mpfem.compaction import CompactionSpec
    from mpfem.compaction.campaign import THESIS_LEVELS, completed, run_path, slug, write_table
    from mpfem.compaction.path import LoadingPath
    from mpfem.io.history import read_history
    from mpfem.mesh.packing import mesh_packing, random_packing
    from mpfem.mesh.packing_io import default_packing_path, read_packing, write_packing

    t0 = time.perf_counter()
    if cfg["n"] is None:
        folder = default_packing_path()
        packing = read_packing(folder)
    else:
        g = random_packing(cfg["n"], seed=7, subdivisions=cfg["subdivisions"])
        packing, _ = mesh_packing(g, workers=1)
        folder = write_packing(packing, out / "packing")
    rep.info(f"packing: {packing.n_particles} granules, {sum(p.mesh.n_tets for p in packing.particles)} tets, "
             f"relative density {packing.relative_density:.3f} ({time.perf_counter() - t0:.1f} s)")
    names, runs, final_cwd = [], {}, {}
    for p in cfg["paths"]:
        name = LoadingPath.parse(p).name
        spec = CompactionSpec(packing=str(folder), path=p, to_density=cfg["to_density"])
        done = completed(out / slug(name)) if cfg["n"] is None else None
        if done is not None and same_physics(spec, out / slug(name) / "compaction.json"):
            # the same run finished before (e.g. by `mpfem campaign`, docs/examples.md): reused
            runs[name] = {k: done[k] for k in ("path", "status", "relative_density_final", "axial_stress_final",
                                                "wall_s", "energy_balance_error", "max_ke_ie_ratio", "steps")}
        else:
            runs[name] = run_path(spec.to_json(), str(out / slug(name)))
        history, _ = read_history(out / slug(name) / "compact.h5")
        final_cwd[name] = float(np.asarray(history["macro"]["complementary_work"])[-1])
        r = runs[name]
        rep.info(f"  {name:10s} {r['status']}, {r['steps']} steps, {r['wall_s']:.1f} s, axial stress "
                 f"{r['axial_stress_final']:.1f} MPa, final cwd {final_cwd[name]:.2f} MJ/m^3, energy balance "
                 f"{100 * r['energy_balance_error']:.3f} %, ALLKE/ALLIE {100 * r['max_ke_ie_ratio']:.1f} %")
        names.append(name)
    reach = (max if cfg.get("thesis_levels") else min)(final_cwd.values())
    levels = [float(v) for v in THESIS_LEVELS if v < 0.98 * reach]
    if len(levels) < 3:
        levels = [round(float(x), 3) for x in np.linspace(0.2, 0.9, 4) * reach]
    rep.info(f"equal-work levels (MJ/m^3): {levels}")
    return write_table(out, names, levels), runs


#: Spec keys that do not change a run's curve (output and bookkeeping), ignored when a finished
#: run is reused; the packing is checked by its initial density instead (None and the default
#: packing's folder are the same packing).
OUTPUT_KEYS = ("packing", "fields_every", "checkpoint_every", "threads", "history_every", "quiet")


def same_physics(spec, compaction_json: Path) -> bool:
    """Whether the run whose spec is ``compaction_json`` is ``spec`` up to output settings."""
    import json

    from mpfem.compaction.path import LoadingPath

    a, b = json.loads(spec.to_json()), json.loads(compaction_json.read_text())
    for d in (a, b):  # "closed-die" and "Closed die" are one path
        d["path"] = LoadingPath.parse(d["path"]).name
    return all(a.get(k) == b.get(k) for k in set(a) | set(b) if k not in OUTPUT_KEYS)


def fit_and_report(label: str, data, rep: Report):
    from mpfem.fit import fit_cocks_sinka, fit_cocks_sinka_levels

    free, free_rep = fit_cocks_sinka(data)
    cons, cons_rep = fit_cocks_sinka(data, closed_die_ratio=CLOSED_DIE_RATIO)
    levels = fit_cocks_sinka_levels(data)
    rep.info(f"{label}: {len(data)} points, free fit RMS r {100 * free_rep.rms_radial_error:.2f} % (max "
             f"{100 * free_rep.max_abs_radial_error:.2f} %), with R = {CLOSED_DIE_RATIO}: "
             f"{100 * cons_rep.rms_radial_error:.2f} %")
    return free, free_rep, cons, cons_rep, levels


def main(quick: bool = False, out_dir: Path | str = Path("mpfem-out") / NAME) -> dict:
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    rep = Report(f"ch7 Cocks-Sinka ellipse ({'quick' if quick else 'full'})")
    sets, pngs = {}, []
    csv = thesis_part(rep, out_dir, sets, pngs)
    campaign = campaign_part(rep, out_dir, CAMPAIGN[quick], sets, pngs)
    print_parameters(rep, sets)
    pngs.append(plot_functions(out_dir / "cocks_sinka_functions.png", sets, campaign["data"]))
    if csv is not None and not quick:
        rep.figures["prediction"] = prediction_part(rep, out_dir, campaign["table"], csv)
        rep.figures["prediction_at_density"] = density_part(rep, out_dir, campaign["table"].parent, csv)
        pngs.append(plot_both(out_dir / "cocks_sinka_thesis_vs_mpfem.png", sets, csv, campaign["data"]))
    rep.info("plots: " + ", ".join(str(p) for p in pngs))
    rep.figures.update({"campaign_rms": campaign["free_report"].rms_radial_error,
                        "campaign_constrained_rms": campaign["constrained_report"].rms_radial_error,
                        "campaign_points": len(campaign["data"]), "campaign_paths": campaign["per_path"],
                        "campaign_table": str(campaign["table"]), "campaign_wall_s": campaign["wall_s"],
                        "thesis_data": str(csv) if csv else None,
                        "parameters": {k: v[0].as_dict() for k, v in sets.items()},
                        "plots": [str(p) for p in pngs]})
    return rep.result()


def thesis_part(rep, out_dir: Path, sets: dict, pngs: list):
    """1. The thesis's Appendix: free and constrained fits, the printed set; the CSV used (or None)."""
    from mpfem.fit import THESIS_PARAMETERS, evaluate_cocks_sinka, load_cocks_sinka_data
    from mpfem.fit.plot import plot_cocks_sinka

    csv = shared_data_file()
    if csv is None:
        rep.info("note: thesis_appendix_kirchhoff.csv not found (set MPFEM_SHARED_DATA to its folder); "
                 "the thesis part is skipped")
        return None
    data = load_cocks_sinka_data(csv)
    free, free_rep, cons, cons_rep, levels = fit_and_report("thesis Appendix", data, rep)
    printed = evaluate_cocks_sinka(THESIS_PARAMETERS, data)
    rep.check("thesis_fit", free_rep.rms_radial_error < TOL["thesis_rms"],
              f"free fit of the thesis data: RMS radial error {100 * free_rep.rms_radial_error:.2f} % "
              f"(< {100 * TOL['thesis_rms']:.0f} %)")
    resid = abs(float(cons.closed_die_residual(CLOSED_DIE_RATIO)))
    ratio = float(cons.closed_die_ratio())
    rep.check("closed_die_constraint", abs(ratio - CLOSED_DIE_RATIO) < TOL["constraint"],
              f"constrained fit: initial closed-die T_e/T_h = {ratio:.8f} (eq. 7-5 residual {resid:.1e}), "
              f"RMS {100 * cons_rep.rms_radial_error:.2f} %")
    rep.check("printed_set", printed.rms_radial_error > TOL["printed_rms"],
              f"the printed parameters on their own data: RMS radial error {100 * printed.rms_radial_error:.1f} % "
              f"(> {100 * TOL['printed_rms']:.0f} %: they do not describe it, see docs/fit.md)")
    pngs.append(plot_cocks_sinka(out_dir / "cocks_sinka_thesis.png", free, data, levels))
    sets["thesis free"] = (free, free_rep)
    sets["thesis R=1.2"] = (cons, cons_rep)
    sets["thesis printed"] = (THESIS_PARAMETERS, printed)
    rep.figures.update({"thesis_rms": free_rep.rms_radial_error,
                        "thesis_constrained_rms": cons_rep.rms_radial_error,
                        "thesis_closed_die_ratio": ratio, "printed_rms": printed.rms_radial_error})
    return csv


def campaign_part(rep, out_dir: Path, cfg: dict, sets: dict, pngs: list) -> dict:
    """2. A campaign of mpfem's own, fitted free (the best bounded start) and constrained."""
    from mpfem.fit import fit_cocks_sinka, load_cocks_sinka_data
    from mpfem.fit.plot import plot_cocks_sinka

    t0 = time.perf_counter()
    table, runs = run_campaign(out_dir / "campaign", cfg, rep)
    t_campaign = time.perf_counter() - t0
    cdata = load_cocks_sinka_data(table)
    per_path = {str(p): int(np.sum(cdata.path == p)) for p in np.unique(cdata.path)}
    ok_runs = all(r["status"] == "completed" and r["energy_balance_error"] < TOL["energy"] for r in runs.values())
    rep.check("campaign_runs", ok_runs and len(per_path) == len(cfg["paths"]) and min(per_path.values()) >= 3,
              f"{len(runs)} paths completed (energy balance < {100 * TOL['energy']:.0f} %), table {table.name}: "
              f"points per path {per_path}")
    cfree, cfree_rep, clevels = best_bounded_fit(rep, cdata, sets)
    ccons, ccons_rep = fit_cocks_sinka(cdata, closed_die_ratio=CLOSED_DIE_RATIO, initial=cfree)
    pngs.append(plot_cocks_sinka(out_dir / "cocks_sinka_campaign.png", cfree, cdata, clevels))
    sets["campaign free"] = (cfree, cfree_rep)
    sets["campaign R=1.2"] = (ccons, ccons_rep)
    return {"data": cdata, "per_path": per_path, "table": table, "wall_s": t_campaign,
            "free_report": cfree_rep, "constrained_report": ccons_rep}


def best_bounded_fit(rep, cdata, sets: dict):
    """(parameters, report, bounded per-level fits): the free campaign fit of least RMS among
    the starts whose semi-axes stay within BOUND_FACTOR of the data's stresses."""
    from mpfem.fit import THESIS_PARAMETERS, fit_cocks_sinka, fit_cocks_sinka_levels

    top = float(cdata.cwd.max())
    smax = float(max(cdata.T_h.max(), cdata.T_e.max()))
    starts = {"default start": None, "printed-set start": THESIS_PARAMETERS}
    if "thesis free" in sets:
        starts["thesis-fit start"] = sets["thesis free"][0]
    candidates = {}
    for label, init in starts.items():
        params, report = fit_cocks_sinka(cdata, initial=init)
        bounded = bool(params.A(top) < BOUND_FACTOR * smax and params.B(top) < BOUND_FACTOR * smax)
        candidates[label] = (params, report, bounded)
        rep.info(f"campaign fit from the {label}: RMS r {100 * report.rms_radial_error:.3f} %, "
                 f"A = {float(params.A(top)):.4g}, "
                 f"B = {float(params.B(top)):.4g}, C = {float(params.C(top)):.4g} MPa at {top:.2f} MJ/m^3"
                 + ("" if bounded else " (degenerate: semi-axes far beyond the data)"))
    ok = {k: v for k, v in candidates.items() if v[2]}
    best = min(ok, key=lambda k: ok[k][1].rms_radial_error) if ok else "default start"
    cfree, cfree_rep, bounded = candidates[best]
    clevels = [lf for lf in fit_cocks_sinka_levels(cdata) if max(lf.A, lf.B) < BOUND_FACTOR * smax]
    if any(not v[2] for v in candidates.values()):
        rep.info("note: the relative radial error tends to 0 for any data as A = C -> infinity with B >> sqrt(A) "
                 "(ellipses through the origin, ever larger); the bounded minimum is the physical one (per-level free "
                 f"ellipses: {len(clevels)} of {len(np.unique(cdata.level))} bounded, only those are plotted)")
    rep.check("campaign_fit", cfree_rep.rms_radial_error < TOL["campaign_rms"] and bounded,
              f"campaign fit ({best}): RMS radial error {100 * cfree_rep.rms_radial_error:.2f} % "
              f"(< {100 * TOL['campaign_rms']:.0f} %) with A, B < {BOUND_FACTOR} x {smax:.1f} MPa at the top level")
    return cfree, cfree_rep, clevels


def print_parameters(rep, sets: dict) -> None:
    """3. The parameter sets side by side, and A, B, C at a few work levels."""
    keys = ("a1", "a2", "a3", "b1", "b2", "b3", "c1", "c2")
    rep.info("parameters (MJ/m^3, MPa):")
    rep.info(f"  {'set':15s} " + " ".join(f"{k:>8s}" for k in keys) + "    RMS r   R(0)")
    for label, (params, report) in sets.items():
        d = params.as_dict()
        rep.info(f"  {label:15s} " + " ".join(f"{d[k]:8.4g}" for k in keys)
                 + f"  {100 * report.rms_radial_error:6.2f}%  {float(params.closed_die_ratio()):.4g}")
    w = np.array([5.0, 20.0, 40.0, 70.0])
    rep.info("  A, B, C at cwd = " + ", ".join(f"{x:g}" for x in w) + " MJ/m^3:")
    for label, (params, _) in sets.items():
        rep.info(f"  {label:15s} A {np.round(params.A(w), 1)}  B {np.round(params.B(w), 1)}  "
                 f"C {np.round(params.C(w), 1)}")


def read_rows(csv: Path) -> dict:
    """{(test, level): row} of an equal-work table (thesis layout), numbers as floats."""
    import csv as csvmod

    out = {}
    with open(csv, newline="") as f:
        for row in csvmod.DictReader(f):
            out[(row["test"], float(row["cwd_level"]))] = {k: (v if k == "test" else float(v)) for k, v in row.items()}
    return out


def prediction_part(rep, out_dir: Path, table: Path, appendix: Path) -> dict:
    """4. mpfem's campaign against the Appendix at equal complementary work: per path and level,
    relative density and Kirchhoff T_e, T_h of both, and the errors of mpfem. The stress errors
    are divided by the Appendix's |T| = (T_e^2 + T_h^2)^1/2 at that point (T_e of the iso path
    and T_h of SR -1/6 are near zero, a relative error of each would be meaningless). The closed
    die is the calibration path (its error is a fit's); the other six are predictions."""
    from mpfem.compaction.cell import THESIS_PARTICLE

    solid = THESIS_PARTICLE["density"] * 1e12  # t/mm^3 -> kg/m^3
    mine, thesis = read_rows(table), read_rows(appendix)
    lines = ["test,cwd_level,rd_mpfem,rd_thesis,T_e_mpfem,T_e_thesis,T_h_mpfem,T_h_thesis,err_rd,err_T_e,err_T_h"]
    rep.info("prediction (mpfem with the identified law against the Appendix, equal complementary work; "
             "errors of T_e, T_h relative to the Appendix's |T|):")
    rep.info(f"  {'path':10s} {'level':>5s} {'rd mpfem':>8s} {'thesis':>7s} {'T_e mpfem':>9s} {'thesis':>7s} "
             f"{'err':>6s} {'T_h mpfem':>9s} {'thesis':>7s} {'err':>6s}")
    summary = {}
    for name in THESIS_PATH_NAMES:
        from mpfem.compaction.path import LoadingPath

        test = LoadingPath.parse(name).name
        levels = sorted(lv for (t, lv) in mine if t == test and (t, lv) in thesis)
        errs = []
        for lv in levels:
            m, t = mine[(test, lv)], thesis[(test, lv)]
            norm = float(np.hypot(t["T_ke"], t["T_kh"]))
            e = (m["density"] / solid - t["density"] / solid, (m["T_ke"] - t["T_ke"]) / norm,
                 (m["T_kh"] - t["T_kh"]) / norm)
            errs.append(e)
            rep.info(f"  {test:10s} {lv:5g} {m['density'] / solid:8.3f} {t['density'] / solid:7.3f} {m['T_ke']:9.2f} "
                     f"{t['T_ke']:7.2f} {100 * e[1]:+5.0f}% {m['T_kh']:9.2f} {t['T_kh']:7.2f} {100 * e[2]:+5.0f}%")
            lines.append(f"{test},{lv:g},{m['density'] / solid:.5g},{t['density'] / solid:.5g},{m['T_ke']:.5g},"
                         f"{t['T_ke']:.5g},{m['T_kh']:.5g},{t['T_kh']:.5g},{e[0]:.4g},{e[1]:.4g},{e[2]:.4g}")
        if errs:
            a = np.asarray(errs)
            summary[test] = {"levels": levels, "role": "fit" if test == CALIBRATION_PATH else "prediction",
                             "mean_err_rd": float(a[:, 0].mean()), "rms_err_T_e": float(np.sqrt(np.mean(a[:, 1] ** 2))),
                             "rms_err_T_h": float(np.sqrt(np.mean(a[:, 2] ** 2)))}
    rep.info("  per path (rms of the errors over its levels; rd: mean difference):")
    for test, d in summary.items():
        rep.info(f"  {test:10s} {d['role']:10s} levels {min(d['levels']):g}-{max(d['levels']):g} MJ/m^3: rd "
                 f"{d['mean_err_rd']:+.3f}, T_e {100 * d['rms_err_T_e']:.0f} %, T_h {100 * d['rms_err_T_h']:.0f} %")
    out = out_dir / "prediction.csv"
    out.write_text("\n".join(lines) + "\n")
    rep.check("prediction", len(summary) == len(THESIS_PATH_NAMES),
              f"every path shares at least one complementary-work level with the Appendix ({len(summary)} of "
              f"{len(THESIS_PATH_NAMES)}); table in {out}")
    return summary


def density_part(rep, out_dir: Path, campaign: Path, appendix: Path) -> dict:
    """4b. The same comparison at the Appendix's densities (mpfem's histories interpolated there),
    which does not depend on how each code counts complementary work: the Appendix's Ω̄ is not
    the ∫ E : dT of its own T and density columns (on the iso path its level 5 exceeds the
    bound E_v T_h = 4.16 MJ/m³ that those columns allow; docs/examples.md), so equal Ω̄ pairs
    states at different densities. Errors relative to the Appendix's |T| as above; Ω̄ of both."""
    from mpfem.compaction.campaign import slug
    from mpfem.compaction.cell import THESIS_PARTICLE
    from mpfem.compaction.path import LoadingPath
    from mpfem.io.history import read_history

    solid = THESIS_PARTICLE["density"] * 1e12  # kg/m^3
    thesis = read_rows(appendix)
    lines = ["test,relative_density,T_e_mpfem,T_e_thesis,T_h_mpfem,T_h_thesis,cwd_mpfem,cwd_thesis,err_T_e,err_T_h"]
    rep.info("prediction at equal relative density (the Appendix's densities up to the runs' end):")
    rep.info(f"  {'path':10s} {'rd':>6s} {'T_e mpfem':>9s} {'thesis':>7s} {'err':>6s} {'T_h mpfem':>9s} {'thesis':>7s} "
             f"{'err':>6s} {'cwd mpfem':>9s} {'thesis':>7s}")
    summary = {}
    for name in THESIS_PATH_NAMES:
        test = LoadingPath.parse(name).name
        history, _ = read_history(campaign / slug(test) / "compact.h5")
        m = {k: np.asarray(v) for k, v in history["macro"].items()}
        errs = []
        for (t, lv), row in sorted(thesis.items(), key=lambda kv: kv[0][1]):
            rd = row["density"] / solid
            if t != test or rd > m["relative_density"][-1]:
                continue
            te, th, cw = (float(np.interp(rd, m["relative_density"], m[k]))
                          for k in ("T_e", "T_h", "complementary_work"))
            norm = float(np.hypot(row["T_ke"], row["T_kh"]))
            e = ((te - row["T_ke"]) / norm, (th - row["T_kh"]) / norm)
            errs.append(e)
            rep.info(f"  {test:10s} {rd:6.3f} {te:9.2f} {row['T_ke']:7.2f} {100 * e[0]:+5.0f}% {th:9.2f} {row['T_kh']:7.2f} "
                     f"{100 * e[1]:+5.0f}% {cw:9.2f} {row['cwd']:7.2f}")
            lines.append(f"{test},{rd:.5g},{te:.5g},{row['T_ke']:.5g},{th:.5g},{row['T_kh']:.5g},{cw:.5g},{row['cwd']:.5g},"
                         f"{e[0]:.4g},{e[1]:.4g}")
        if errs:
            a = np.asarray(errs)
            summary[test] = {"role": "fit" if test == CALIBRATION_PATH else "prediction", "points": len(errs),
                             "mean_err_T_e": float(a[:, 0].mean()), "mean_err_T_h": float(a[:, 1].mean())}
    rep.info("  per path (mean error over its points, relative to |T|):")
    for test, d in summary.items():
        rep.info(f"  {test:10s} {d['role']:10s} {d['points']:2d} points: T_e {100 * d['mean_err_T_e']:+.0f} %, "
                 f"T_h {100 * d['mean_err_T_h']:+.0f} %")
    (out_dir / "prediction_at_density.csv").write_text("\n".join(lines) + "\n")
    return summary


def plot_both(png: Path, sets: dict, appendix: Path, cdata) -> Path:
    """Fig. 7-3 for both: the free Cocks-Sinka fits of the Appendix (dashed) and of mpfem's
    campaign (solid) at the levels both reach, with both data sets (open: thesis, filled: mpfem)."""
    from mpfem.fit import load_cocks_sinka_data

    tdata = load_cocks_sinka_data(appendix)
    common = [lv for lv in np.unique(cdata.level) if np.any(tdata.level == lv)]
    plt = pyplot()
    fig, ax = plt.subplots(figsize=(7, 5.5))
    colours = plt.get_cmap("viridis")(np.linspace(0.0, 0.9, max(len(common), 1)))
    for lv, colour in zip(common, colours):
        for label, data, ls in (("thesis free", tdata, "--"), ("campaign free", cdata, "-")):
            w = float(np.mean(data.cwd[data.level == lv]))
            th, te = sets[label][0].contour(w, 181)
            ax.plot(th, te, ls, color=colour, lw=1.1, label=f"{lv:g} MJ/m³" if ls == "-" else None)
            m = data.level == lv
            ax.plot(data.T_h[m], data.T_e[m], "o", ms=4, color=colour, mfc="none" if ls == "--" else colour)
    ax.plot([], [], "k--", label="thesis Appendix, fit (open: data)")
    ax.plot([], [], "k-", label="mpfem, identified law, fit (filled: data)")
    top = max(float(cdata.T_h.max()), float(cdata.T_e.max()),
              max((float(tdata.T_h[tdata.level == lv].max()) for lv in common), default=0.0))
    ax.set_xlim(0.0, 1.1 * top)
    ax.set_ylim(0.0, 1.1 * top)
    ax.set_xlabel("Kirchhoff hydrostatic stress $T_h$ (MPa)")
    ax.set_ylabel("Kirchhoff effective stress $T_e$ (MPa)")
    ax.set_title("Equal complementary work: thesis (dashed) and mpfem (solid) (Fig. 7-3)")
    ax.grid(True, lw=0.3)
    ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(png, dpi=110)
    plt.close(fig)
    return png


def plot_functions(png: Path, sets: dict, cdata) -> Path:
    """A, B, C of every set against the complementary work (thesis Fig. 7-4)."""
    plt = pyplot()
    fig, axs = plt.subplots(1, 3, figsize=(13, 4))
    ww = np.linspace(0.05, max(70.0, float(cdata.cwd.max())), 200)
    for label, (params, _) in sets.items():
        top_of_data = float(cdata.cwd.max()) if label.startswith("campaign") else 70.0
        inside = ww <= top_of_data
        for ax, f in zip(axs, ("A", "B", "C")):
            line, = ax.plot(ww[inside], getattr(params, f)(ww[inside]), label=label)
            ax.plot(ww[~inside], getattr(params, f)(ww[~inside]), ":", color=line.get_color())
    for ax, f in zip(axs, ("A", "B", "C")):
        ax.set_xlabel("complementary work per unit initial volume (MJ/m^3)")
        ax.set_ylabel(f"{f} (MPa)")
        ax.set_ylim(bottom=0)
    axs[0].set_ylim(0, 120)
    axs[0].legend(fontsize=7)
    fig.suptitle("Cocks-Sinka functions: thesis data, printed set, mpfem campaign "
                 "(Fig. 7-4; dotted: beyond the data)")
    fig.tight_layout()
    fig.savefig(png, dpi=110)
    plt.close(fig)
    return png


if __name__ == "__main__":
    run_main(main, NAME)
