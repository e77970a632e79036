"""Mass-based against geometric penalty springs on the main job (`mpfem compact` defaults,
closed die to 0.85): steps, dt against the target, wall time, penetration, overlap volume and
the stress-density curve against a reference run (4x smaller target increment, 10x stiffer
springs than the mass-based run).

    python benchmarks/bench_penalty.py [--to-density 0.85] [--runs geometric,mass,reference] [--json]
    python benchmarks/bench_penalty.py --runs geometric,selective_f10,selective_f10_dt5e-8 [--save-reference F]
    python benchmarks/bench_penalty.py --assembled-check 415 --scale 10 --spring-omega-dt 1.8

``selective``: the geometric default springs with contact-aware selective mass scaling
(``contact_mass_scaling``, the compaction default since issue 15), at the target increment;
``geometric`` the same springs without it (``contact_mass_scaling`` false: the springs cut the
increment; at f = 1 the default before issue 15); the named runs (PATTERN) vary the contact
scale and the target; the accuracy check of a run at scale f is ``reference_f{10 f}``, the
geometric springs 10x stiffer at a 4x smaller target without selective mass scaling (the springs
then cut its increment further). ``--save-reference F`` writes the
reference's row to F (JSON) and ``--reference F`` reads it instead of running it again.

The issue-15 choice of the defaults (docs/performance.md "New compaction defaults")::

    python benchmarks/bench_penalty.py --runs selective_f1,selective_f1.25,selective_f1.5,selective_f2 --json
    python benchmarks/bench_penalty.py --runs selective_f12.5_dt5e-8,selective_f1.25_dt5e-8,selective_f10_dt5e-8 --json

The issue-15 accuracy check of each setting against its own reference, and the references
extrapolated to no inertia and rigid contact (docs/performance.md "Accuracy check")::

    python benchmarks/bench_penalty.py --runs selective_f2.5,selective_f25_dt5e-8,selective_f2.5_slow2 --json
    python benchmarks/bench_penalty.py --runs "" --own --extrapolate --rows ROWS.json,MORE_ROWS.json

Those rows (docs/logs/acc_2026-12-15/) were made with the hardening table shipped before
session 7; ``--config docs/logs/hard_2026-12-15/warm.toml`` runs a new row on that table (each
row records its ``hardening``).

Runs one after the other (each ~0.3-1.5 CPU min on one core; ``reference_f10`` ~8 CPU min,
132 811 steps); prints one row per run and the largest relative difference of Sigma_a against
the reference at rho 0.6, 0.7, 0.8 (and 0.85).
"""

from __future__ import annotations

import argparse
import json
import re
import time

import numpy as np

from mpfem.compaction.cell import COMPACTION_PENALTY_SCALE, DEFAULT_TARGET_DT
from mpfem.contact.walls import MIRROR_WALL_SCALE_FACTOR

#: The reference run's target increment is this fraction of the default target...
REFERENCE_DT_FRACTION = 0.25
#: ... and its springs are this many times the mass-based default's: k = s m / dt^2 with
#: s = 0.1 * scale, and m ~ dt^2 on mass-scaled nodes (m / dt^2 does not change with the
#: target), so scale = STIFFER (s = 1: the springs then cut the reference's increment).
REFERENCE_STIFFER = 10.0
#: Relative densities the curves are compared at.
DENSITIES = (0.6, 0.7, 0.8, 0.85)
#: An extrapolation (Sigma(f) = Sigma_inf - C / f, Sigma(N) = Sigma_qs + B / N^2) needs two
#: points (scales f, step counts N) for its two unknowns and one more to show the law holds
#: (its residual).
EXTRAPOLATION_MIN_POINTS = 3

RUNS = {
    "geometric": {"stiffness": "geometric"},
    "mass": {"stiffness": "mass"},
    "mass_s0.3": {"stiffness": "mass", "scale": 3.0},  # s = 0.3: the most that keeps one pair within the bound
    "reference": {"stiffness": "mass", "target_dt": REFERENCE_DT_FRACTION * DEFAULT_TARGET_DT,
                  "scale": REFERENCE_STIFFER},
    "selective": {"stiffness": "geometric", "contact_mass_scaling": True},
    # the accuracy check of the default springs (f = 1): reference_f10 by its earlier name
    "reference_geometric": {"stiffness": "geometric", "target_dt": REFERENCE_DT_FRACTION * DEFAULT_TARGET_DT,
                            "scale": REFERENCE_STIFFER},
}
#: Runs named by pattern: ``selective_fF`` (contact-aware selective mass scaling at contact scale F),
#: ``geometric_fF`` (the same springs without it: they cut the increment), ``reference_fF`` (the
#: geometric springs at scale F, target REFERENCE_DT_FRACTION of the default, no selective: the
#: accuracy check of a run at scale F / REFERENCE_STIFFER); any of them with ``_dtT`` (a target
#: increment T s instead) and ``_slowK`` (the loading time K times the default's, so a K times
#: slower loading). Walls follow the mirror rule (MIRROR_WALL_SCALE_FACTOR x F).
PATTERN = re.compile(r"^(selective|geometric|reference)(?:_f([0-9.]+))?(?:_dt([0-9.eE+-]+?))?(?:_slow([0-9.]+))?$")


def options(name: str) -> dict:
    """The CompactionSpec options of run ``name`` (RUNS or PATTERN)."""
    if name in RUNS:
        return RUNS[name]
    match = PATTERN.match(name)
    if match is None:
        raise SystemExit(f"unknown run {name!r}: one of {sorted(RUNS)} or {PATTERN.pattern}")
    kind, scale, dt, slow = match.groups()
    opts = {"stiffness": "geometric", "contact_mass_scaling": kind == "selective"}
    if scale is not None:
        opts["scale"] = float(scale)
    if kind == "reference":
        opts["target_dt"] = REFERENCE_DT_FRACTION * DEFAULT_TARGET_DT
    if dt is not None:
        opts["target_dt"] = float(dt)
    if slow is not None:
        opts["loading_time_factor"] = float(slow)
    return opts


def _number(x: float) -> str:
    """x as the run names spell it (5e-8, 12.5)."""
    return f"{x:g}".replace("e-0", "e-").replace("e+0", "e+")


def own_reference(name: str) -> str | None:
    """The name of the accuracy check of selective run ``name`` (issue 15: a run with a
    REFERENCE_DT_FRACTION smaller increment and REFERENCE_STIFFER times stiffer penalty, the same
    loading, selective as well); None for a run of another kind."""
    match = PATTERN.match(name)
    if match is None or match.group(1) != "selective":
        return None
    opts = options(name)
    scale = opts.get("scale", COMPACTION_PENALTY_SCALE)
    dt = opts.get("target_dt", DEFAULT_TARGET_DT)
    slow = f"_slow{_number(opts['loading_time_factor'])}" if "loading_time_factor" in opts else ""
    return f"selective_f{_number(REFERENCE_STIFFER * scale)}_dt{_number(REFERENCE_DT_FRACTION * dt)}{slow}"


def _fit(x: np.ndarray, y: np.ndarray) -> tuple:
    """Least-squares y = a + b x: (a, b, largest residual over a)."""
    design = np.column_stack([np.ones_like(x), x])
    (a, b), *_ = np.linalg.lstsq(design, y, rcond=None)
    return float(a), float(b), float(np.max(np.abs(design @ (a, b) - y)) / abs(a))


#: Exponents p of the inertia extrapolation Sigma(N) = Sigma_qs + B / N^p: 2 for a stress like
#: the kinetic energy (m v^2, m ~ dt^2 mass-scaled, v ~ 1 / T, so ~ (dt / T)^2 = 1 / N^2), 1 for
#: one like the wave impedance or the bulk viscosity (rho c v and rho c L eps_dot, rho c ~ dt:
#: ~ 1 / N). Both are fitted; over a factor 2 in N they differ by the spread of Sigma_qs.
INERTIA_EXPONENTS = (1, 2)


def inertia_extrapolation(rows: list, exponent: int = 2) -> list:
    """The inertia of the mass-scaled run, independently of any reference: for the selective
    rows at one scale f with at least EXTRAPOLATION_MIN_POINTS step counts N (a smaller target or a
    longer loading: the same at the same N, measured), a least-squares fit Sigma_a(N) = Sigma_qs
    + B / N^exponent at each density (INERTIA_EXPONENTS), Sigma_qs the quasi-static curve at
    that f; each row's difference to Sigma_qs and the fit's largest residual."""
    groups = {}
    for r in rows:
        if PATTERN.match(r["run"]) is None or not r["run"].startswith("selective"):
            continue
        groups.setdefault(options(r["run"]).get("scale", COMPACTION_PENALTY_SCALE), []).append(r)
    out = []
    for scale, members in sorted(groups.items()):
        if len({r["steps"] for r in members}) < EXTRAPOLATION_MIN_POINTS:
            continue
        fit = {"scale": scale, "exponent": exponent, "steps": sorted(r["steps"] for r in members),
               "sigma_qs_MPa": {}, "B_MPa": {}, "max_residual_rel": {}, "rows": {}}
        for d in (f"{d:g}" for d in DENSITIES):
            pts = [(r["steps"], r["sigma_a_MPa"][d]) for r in members if d in r["sigma_a_MPa"]]
            if len({n for n, _ in pts}) < EXTRAPOLATION_MIN_POINTS:
                continue
            a, b, res = _fit(np.array([float(n) ** -exponent for n, _ in pts]), np.array([v for _, v in pts]))
            fit["sigma_qs_MPa"][d], fit["B_MPa"][d], fit["max_residual_rel"][d] = a, b, res
        for r in members:
            fit["rows"][r["run"]] = {d: r["sigma_a_MPa"][d] / v - 1.0 for d, v in fit["sigma_qs_MPa"].items()}
        out.append(fit)
    return out


def rigid_quasi_static(inertia_fits: list) -> dict | None:
    """The curve of rigid contact without inertia, from no single run: the quasi-static curves
    Sigma_qs(f) of inertia_extrapolation (three or more f) fitted by Sigma_qs(f) = Sigma_rq - C / f."""
    if len(inertia_fits) < EXTRAPOLATION_MIN_POINTS:
        return None
    out = {"scales": [fit["scale"] for fit in inertia_fits], "sigma_rq_MPa": {}, "C_MPa": {}, "max_residual_rel": {}}
    for d in (f"{d:g}" for d in DENSITIES):
        pts = [(fit["scale"], fit["sigma_qs_MPa"][d]) for fit in inertia_fits if d in fit["sigma_qs_MPa"]]
        if len(pts) < EXTRAPOLATION_MIN_POINTS:
            continue
        s_rq, slope, res = _fit(np.array([1.0 / f for f, _ in pts]), np.array([v for _, v in pts]))
        out["sigma_rq_MPa"][d], out["C_MPa"][d], out["max_residual_rel"][d] = s_rq, -slope, res
    return out


def compliance_extrapolation(rows: list) -> list:
    """The penalty law's compliance, independently of any one stiff run: for the selective rows
    that share a target increment and loading (at least EXTRAPOLATION_MIN_POINTS scales f), a
    least-squares fit Sigma_a(f) = Sigma_inf - C / f at each density (a penalty spring in series
    with the compact: the stress lost to the springs' give falls as 1 / f), Sigma_inf the
    curve of rigid contact at that increment; each row's difference to Sigma_inf and the fit's
    largest residual."""
    groups = {}
    for r in rows:
        if PATTERN.match(r["run"]) is None or not r["run"].startswith("selective"):
            continue
        opts = options(r["run"])
        key = (opts.get("target_dt", DEFAULT_TARGET_DT), opts.get("loading_time_factor", 1.0))
        groups.setdefault(key, []).append((opts.get("scale", COMPACTION_PENALTY_SCALE), r))
    out = []
    for (dt, slow), members in sorted(groups.items()):
        if len({f for f, _ in members}) < EXTRAPOLATION_MIN_POINTS:
            continue
        fit = {"target_dt": dt, "loading_time_factor": slow, "scales": sorted(f for f, _ in members),
               "sigma_inf_MPa": {}, "C_MPa": {}, "max_residual_rel": {}, "rows": {}}
        for d in (f"{d:g}" for d in DENSITIES):
            pts = [(f, r["sigma_a_MPa"][d]) for f, r in members if d in r["sigma_a_MPa"]]
            if len(pts) < EXTRAPOLATION_MIN_POINTS:
                continue
            s_inf, slope, res = _fit(np.array([1.0 / f for f, _ in pts]), np.array([v for _, v in pts]))
            fit["sigma_inf_MPa"][d], fit["C_MPa"][d], fit["max_residual_rel"][d] = s_inf, -slope, res
        for f, r in members:
            fit["rows"][r["run"]] = {d: r["sigma_a_MPa"][d] / v - 1.0 for d, v in fit["sigma_inf_MPa"].items()
                                     if d in r["sigma_a_MPa"]}
        out.append(fit)
    return out


def run(name: str, to_density: float, threads: int | None, base: dict | None = None) -> dict:
    """One run; ``base``: CompactionSpec keys under the run's own (``--config``, e.g. a
    ``[material] hardening`` table: the rows of one study share the material)."""
    from mpfem.compaction import CompactionSpec, CompactionTest
    from mpfem.solver import contact_mass

    opts = options(name)
    kw = dict(base or {})
    kw["stiffness"] = opts["stiffness"]
    if "target_dt" in opts:
        kw["mass_scaling"] = {"target_dt": opts["target_dt"]}
    if "scale" in opts:  # the walls follow the mirror rule (compaction.cell), as the shipped defaults do
        kw["contact_penalty_scale"] = opts["scale"]
        kw["wall_penalty_scale"] = MIRROR_WALL_SCALE_FACTOR * opts["scale"]
    kw["contact_mass_scaling"] = bool(opts.get("contact_mass_scaling"))
    spec = CompactionSpec(to_density=to_density, threads=threads, **kw)
    if "loading_time_factor" in opts:  # the default loading time of this run, K times longer
        spec = CompactionSpec(to_density=to_density, threads=threads,
                              duration=opts["loading_time_factor"] * CompactionTest(spec).duration, **kw)
    t0, c0 = time.perf_counter(), time.process_time()
    test = CompactionTest(spec)
    result = test.run()
    wall, cpu = time.perf_counter() - t0, time.process_time() - c0
    s, macro = result.summary, result.macro
    rho, sigma = np.asarray(macro["relative_density"]), np.asarray(macro["Sigma_a"])
    order = np.argsort(rho, kind="stable")
    curve = {f"{d:g}": float(np.interp(d, rho[order], sigma[order])) for d in DENSITIES if rho.max() >= d - 1e-3}
    added = result.result.history.get("terms", {}).get("contact_mass", {}).get("added_mass")
    added_at = None if added is None else {
        f"{d:g}": float(np.interp(d, rho[order], np.asarray(added)[order])) for d in DENSITIES if rho.max() >= d - 1e-3}
    return {"run": name, "steps": s["steps"], "dt": s["dt"], "target_dt": spec.mass_scaling["target_dt"],
            "contact_penalty_scale": spec.contact_penalty_scale, "duration_s": test.duration,
            "hardening": [list(r) for r in spec.hardening],
            "wall_s": wall, "cpu_s": cpu, "elements": s["elements"],
            "max_penetration_mm": s.get("max_penetration"),
            "overlap_volume_fraction_max": s.get("overlap_volume_fraction_max"),
            "wall_penetration_max_mm": s.get("wall_penetration_max"),
            "max_ke_ie_ratio": s.get("max_ke_ie_ratio"), "energy_balance_error": s.get("energy_balance_error"),
            "increment_limited_by": s.get("increment_limited_by"), "loading_time_rule": s.get("loading_time_rule"),
            "sigma_a_MPa": curve,
            "spring_omega_dt": contact_mass.SPRING_OMEGA_DT if spec.contact_mass_scaling else None,
            "contact_added_mass_max": s.get("contact_added_mass_max"),
            "contact_added_mass_final": s.get("contact_added_mass_final"), "contact_added_mass_at": added_at}


def overhead(steps: int, threads: int | None) -> dict:
    """CPU time per step of the selective mass scaling term's ``apply`` (springs summed, masses
    grown) against the whole step, over the first ``steps`` steps of the ``selective`` run."""
    from mpfem.compaction import CompactionSpec, CompactionTest
    from mpfem.solver.contact_mass import ContactMassScaling

    spent = [0.0]
    apply = ContactMassScaling.apply

    def timed(self, model, state):
        c0 = time.process_time()
        apply(self, model, state)
        spent[0] += time.process_time() - c0

    test = CompactionTest(CompactionSpec(contact_mass_scaling=True, threads=threads))
    build = test.simulation

    def first_steps():
        sim = build()
        sim.max_steps = steps
        return sim

    test.simulation = first_steps
    ContactMassScaling.apply = timed
    try:
        c0 = time.process_time()
        test.run()
        total = time.process_time() - c0
    finally:
        ContactMassScaling.apply = apply
    return {"steps": steps, "cpu_s": total, "contact_mass_apply_cpu_s": spent[0], "share": spent[0] / total}


def assembled_check(steps: int, scale: float, threads: int | None) -> dict:
    """The selective run at contact scale ``scale`` stopped after ``steps`` steps: the critical
    increment 2 / sqrt(lambda_max) of the assembled M^-1 (K + S) (scipy eigsh; K the elements'
    stiffness, study.stability; S the walls' springs k n n^T on every node within the skin of a
    wall, acting or about to; particle contact left out) with the grown masses and with the
    masses before, beside the increment taken: a linear-stability check of the masses' sizing."""
    import scipy.sparse as sp
    import scipy.sparse.linalg as sla

    from mpfem.compaction import CompactionSpec, CompactionTest
    from mpfem.solver.contact_mass import ContactMassScaling
    from mpfem.study.stability import assembled_stiffness

    test = CompactionTest(CompactionSpec(contact_penalty_scale=scale, wall_penalty_scale=MIRROR_WALL_SCALE_FACTOR * scale,
                                         contact_mass_scaling=True, threads=threads))
    build, held = test.simulation, {}

    def first_steps():
        held["sim"] = sim = build()
        sim.max_steps = steps
        return sim

    test.simulation = first_steps
    result = test.run()
    sim = held["sim"]
    model = sim.model
    selective = next(t for t in sim.terms if isinstance(t, ContactMassScaling))
    rows, cols, vals = [], [], []
    for wall in (t for t in sim.terms if getattr(t, "kind", "") == "wall"):
        near = wall.gap < selective.skin
        block = np.outer(wall.normal, wall.normal)
        for a, k in zip(wall.nodes[near], wall.k[near]):
            for i in range(3):
                for j in range(3):
                    rows.append(3 * a + i)
                    cols.append(3 * a + j)
                    vals.append(k * block[i, j])
    n = 3 * model.n_nodes
    K = assembled_stiffness(model) + sp.csr_matrix((vals, (rows, cols)), shape=(n, n))
    out = {"steps": steps, "scale": scale, "dt": result.summary["dt"], "spring_omega_dt": selective.spring_omega_dt,
           "wall_nodes_within_skin": len(rows) // 9}
    for label, mass in (("grown", model.masses.mass), ("before", selective.mass0)):
        s = sp.diags(np.repeat(1.0 / np.sqrt(mass), 3))
        lam = float(sla.eigsh(s @ K @ s, k=1, which="LA", return_eigenvectors=False, tol=1e-8)[0])
        out[f"critical_dt_{label}_masses"] = 2.0 / float(np.sqrt(lam))
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--to-density", type=float, default=0.85)
    ap.add_argument("--runs", default="geometric,mass,reference")
    ap.add_argument("--threads", type=int)
    ap.add_argument("--config", help="a compaction file whose keys every run starts from (its own settings "
                    "on top), e.g. a [material] hardening table to compare with rows made with it")
    ap.add_argument("--json", action="store_true")
    ap.add_argument("--save-reference", help="write the reference run's row to this JSON file")
    ap.add_argument("--reference", help="read the reference row from this JSON file (not run again)")
    ap.add_argument("--spring-omega-dt", type=float,
                    help="the selective runs' SPRING_OMEGA_DT (solver.contact_mass; default: the shipped one)")
    ap.add_argument("--against", help="the run (or --reference row) the others are compared with "
                    "(default: the first whose name starts with 'reference')")
    ap.add_argument("--assembled-check", type=int, metavar="STEPS",
                    help="only the linear-stability check of the selective run at --scale after STEPS steps")
    ap.add_argument("--scale", type=float, default=10.0, help="contact scale of --assembled-check")
    ap.add_argument("--overhead-steps", type=int, help="only time the selective term's share over N steps")
    ap.add_argument("--rows", help="comma-separated JSON files of rows saved by earlier runs (--json output "
                    "or one row), compared as if run now")
    ap.add_argument("--own", action="store_true", help="compare each selective run with its own accuracy "
                    "check (own_reference: 10x its f, a 4x smaller target, the same loading) where that row is there")
    ap.add_argument("--extrapolate", action="store_true", help="fit Sigma_a = Sigma_inf - C / f over the "
                    "selective rows of each target and loading with three or more f; Sigma_a = Sigma_qs + B / N^p "
                    "(p = 1, 2) over those of each f with three or more step counts N; Sigma_qs(f) = Sigma_rq - C / f; "
                    "compare each row with them")
    args = ap.parse_args()
    if args.spring_omega_dt is not None:
        from mpfem.solver import contact_mass

        contact_mass.SPRING_OMEGA_DT = args.spring_omega_dt
    if args.assembled_check:
        print(json.dumps(assembled_check(args.assembled_check, args.scale, args.threads)))
        return
    if args.overhead_steps:
        print(json.dumps(overhead(args.overhead_steps, args.threads)))
        return
    base = None
    if args.config:
        from mpfem.compaction.config import read_config

        base = read_config(args.config)["spec"]
    rows = [run(n, args.to_density, args.threads, base) for n in args.runs.split(",") if n]
    for path in (args.rows or "").split(","):
        if path:
            with open(path) as f:
                saved = json.load(f)
            rows.extend(saved if isinstance(saved, list) else [saved])
    if args.reference:
        with open(args.reference) as f:
            rows.append(json.load(f))
    ref = next((r for r in rows if r["run"] == args.against), None) if args.against else \
        next((r for r in rows if r["run"].startswith("reference")), None)
    if args.save_reference and ref is not None:
        with open(args.save_reference, "w") as f:
            json.dump(ref, f, indent=1)
    for r in rows:
        if ref is not None:
            errs = [abs(r["sigma_a_MPa"][d] / ref["sigma_a_MPa"][d] - 1.0) for d in ref["sigma_a_MPa"]
                    if d in r["sigma_a_MPa"]]
            r["max_rel_error_vs_reference"] = max(errs) if errs else None
        own = next((o for o in rows if o["run"] == own_reference(r["run"])), None) if args.own else None
        if own is not None:
            r["own_reference"] = own["run"]
            r["rel_error_vs_own_reference"] = {d: r["sigma_a_MPa"][d] / v - 1.0 for d, v in own["sigma_a_MPa"].items()
                                               if d in r["sigma_a_MPa"]}
            r["max_rel_error_vs_own_reference"] = max(abs(e) for e in r["rel_error_vs_own_reference"].values())
        if args.json:
            continue
        cpu = r.get("cpu_s", float("nan"))
        print(f"{r['run']:>10}: steps {r['steps']}, dt {r['dt']:.3g} s (target {r['target_dt']}), "
              f"wall {r['wall_s']:.1f} s (CPU {cpu:.1f} s), max penetration {r['max_penetration_mm']}, "
              f"overlap fraction max {r['overlap_volume_fraction_max']}, "
              f"wall penetration max {r.get('wall_penetration_max_mm')}, KE/IE {r['max_ke_ie_ratio']}, "
              f"energy error {r['energy_balance_error']}, limited by {r['increment_limited_by']}")
        print(f"{'':>12}Sigma_a {r['sigma_a_MPa']}, max rel. error vs reference {r.get('max_rel_error_vs_reference')}")
        if r.get("contact_added_mass_max") is not None:
            print(f"{'':>12}contact added mass (fraction of the model mass): max {r['contact_added_mass_max']:.4g}, "
                  f"final {r['contact_added_mass_final']:.4g}, at the densities {r.get('contact_added_mass_at')}")
        if "own_reference" in r:
            diff = " / ".join(f"{100 * e:+.2f}" for e in r["rel_error_vs_own_reference"].values())
            print(f"{'':>12}against its own reference {r['own_reference']}: {diff} %, "
                  f"max {100 * r['max_rel_error_vs_own_reference']:.2f} %")
    fits = compliance_extrapolation(rows) if args.extrapolate else []
    slow = {p: inertia_extrapolation(rows, p) for p in INERTIA_EXPONENTS} if args.extrapolate else {}
    rigid = {p: rigid_quasi_static(fits_p) for p, fits_p in slow.items()}
    for p, rq in rigid.items():
        for r in rows if rq is not None else ():
            r[f"rel_error_vs_rigid_quasi_static_N{p}"] = {d: r["sigma_a_MPa"][d] / v - 1.0 for d, v in
                                                          rq["sigma_rq_MPa"].items() if d in r["sigma_a_MPa"]}
    if args.json:
        print(json.dumps({"rows": rows, "extrapolation": fits, "inertia_extrapolation": slow,
                          "rigid_quasi_static": rigid} if args.extrapolate else rows, indent=1))
        return
    for p, fits_p in slow.items():
        for fit in fits_p:
            print(f"Sigma(N) = Sigma_qs + B / N^{p} at f = {fit['scale']:g}, N = {fit['steps']}: "
                  f"Sigma_qs {fit['sigma_qs_MPa']}, B {fit['B_MPa']}, "
                  f"largest residual (of Sigma_qs) {fit['max_residual_rel']}")
            for name, diff in fit["rows"].items():
                print(f"{'':>12}{name} against Sigma_qs: "
                      + " / ".join(f"{100 * e:+.2f}" for e in diff.values()) + " %")
    for p, rq in rigid.items():
        if rq is None:
            continue
        print(f"Sigma_qs(f) (B / N^{p}) = Sigma_rq - C / f over f = {rq['scales']}: "
              f"Sigma_rq {rq['sigma_rq_MPa']}, C {rq['C_MPa']}, "
              f"largest residual (of Sigma_rq) {rq['max_residual_rel']}")
        for r in rows:
            print(f"{'':>12}{r['run']} against Sigma_rq: "
                  + " / ".join(f"{100 * e:+.2f}" for e in r[f"rel_error_vs_rigid_quasi_static_N{p}"].values()) + " %")
    for fit in fits:
        print(f"Sigma(f) = Sigma_inf - C / f at target {fit['target_dt']:g} s, "
              f"loading x{fit['loading_time_factor']:g}, "
              f"f = {fit['scales']}: Sigma_inf {fit['sigma_inf_MPa']}, C {fit['C_MPa']}, "
              f"largest residual (of Sigma_inf) {fit['max_residual_rel']}")
        for name, diff in fit["rows"].items():
            print(f"{'':>12}{name} against Sigma_inf: " + " / ".join(f"{100 * e:+.2f}" for e in diff.values()) + " %")


if __name__ == "__main__":
    main()
