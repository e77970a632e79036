"""The issue-15 accuracy check read over several packings: a run and its reference (a 4x smaller
target increment, 10x stiffer penalty: ``bench_penalty.own_reference``) on each of several
27-granule packings, and the paired difference of their stress-density curves averaged over the
packings, with its standard error.

    python benchmarks/bench_penalty_seeds.py --seeds default,1-5,7-11 --packings /work/s8seeds --out ROWS_DIR
    python benchmarks/bench_penalty_seeds.py --seeds 1-4 --runs selective_f25_dt2.5e-8 --out ROWS_DIR
    python benchmarks/bench_penalty_seeds.py --rows ROWS_DIR [--pair selective_f25_dt2.5e-8:selective_f25_dt5e-8] [--json]

Why: on one 27-granule packing the curve scatters by a few % with any change of step count (force
chains that form or break a step earlier), so the difference of one run to its reference is a
sample of that scatter plus the discretisation error the check is about (docs/performance.md
"The 2 % check on the shipped table"). Over packings the scatter averages out and the paired
difference's mean estimates the discretisation error, its standard error how well.

``--seeds``: packings ``default`` (the embedded one) and seeds S (ranges ``A-B``), generated with
the embedded default's own generator parameters (``mpfem.data.default_packing.make_default``:
27 granules, mean radius 0.43 mm, 10 % radius spread, 3 % roughness, every granule meshed by
gmsh), seed S instead of 6, into ``--packings``/seedS when that folder has no packing.json
(seed 6 is the embedded default, to the bit). Every run of ``--runs`` (default: the shipped
default ``selective_f{COMPACTION_PENALTY_SCALE}`` and its own reference) on every packing, one at
a time; each row is saved to ``--out``/seedS_RUN.json as it finishes, and a row already there is
not run again (the study resumes).

The comparison (``--rows`` FOLDER or comma-separated files; also after ``--seeds``): for each
pair ``CANDIDATE:REFERENCE`` (``--pair``, repeatable; default the shipped default and its own
reference) over the packings that have both rows, at each density: the paired relative
difference d = Sigma_a(candidate) / Sigma_a(reference) - 1 per packing, its mean and standard
error SE = std(d, ddof 1) / sqrt(n); the relative difference of the mean curves,
mean(candidate) / mean(reference) - 1 (with its SE to first order, the ratio estimator). The
verdict at each density and over all (VERDICT_RULE): **met** where |mean| + 2 SE <= 2 %,
**not met** where |mean| - 2 SE > 2 % (the difference exceeds 2 % beyond the packings' scatter),
**undecided** otherwise (2 % lies within two standard errors of the mean: more packings needed).

Runs one after the other on one thread (``--threads``): each default run ~15-25 CPU s, each
reference ~1-2 CPU min, ``selective_f25_dt2.5e-8`` ~3 CPU min (27 granules).
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from pathlib import Path

import numpy as np

from bench_penalty import DENSITIES, own_reference, run

from mpfem.compaction.cell import COMPACTION_PENALTY_SCALE

#: The shipped default run's name in bench_penalty.py (contact-aware selective mass scaling at the
#: compaction penalty scale, walls by the mirror rule, the default target increment).
DEFAULT_RUN = f"selective_f{COMPACTION_PENALTY_SCALE:g}"
#: The issue's accuracy bound on the stress-density curve (relative).
TOLERANCE = 0.02
#: Standard errors that the mean difference must stay clear of the bound by: about a 95 % two-sided
#: interval for a normal mean (a t interval would ask 2.26 SE at n = 10 packings, 2.78 at n = 5).
SE_MARGIN = 2.0
VERDICT_RULE = (f"met if |mean| + {SE_MARGIN:g} SE <= {100 * TOLERANCE:g} %, not met if |mean| - {SE_MARGIN:g} SE > "
                f"{100 * TOLERANCE:g} %, else undecided (SE = std(d, ddof 1) / sqrt(n) over n packings)")
#: Loading times that agree to this relative tolerance are the same (a float written to JSON and read
#: back is the same to the bit; this only keeps a rounding from forcing a rerun).
SAME_LOADING_RTOL = 1e-12
#: Subfolder of the rows' folder for rows made at their own loading time, replaced by a rerun at
#: the --loading-of run's (kept: they show what the loading time alone changes).
OWN_LOADING = "own_loading"
#: Name of the embedded default packing among the seeds.
DEFAULT_PACKING = "default"


def parse_seeds(text: str) -> list:
    """``default,1-5,7`` -> ["default", 1, 2, 3, 4, 5, 7]; a part with a ``/`` is a packing folder
    of its own (any packing, e.g. ``mpfem packing --n 216 --seed 1``), kept as given."""
    out = []
    for part in (p.strip() for p in text.split(",") if p.strip()):
        if part == DEFAULT_PACKING or "/" in part:
            out.append(part)
        elif "-" in part:
            a, b = (int(x) for x in part.split("-", 1))
            out.extend(range(a, b + 1))
        else:
            out.append(int(part))
    return out


def packing_folder(seed, root: Path) -> str | None:
    """The packing of ``seed`` (None: the embedded default), generated into root/seedS with the
    embedded default's generator parameters when it is not there yet."""
    if seed == DEFAULT_PACKING:
        return None
    if isinstance(seed, str):
        return seed
    from mpfem.data.default_packing.make_default import PARAMS
    from mpfem.mesh.packing import mesh_packing, random_packing
    from mpfem.mesh.packing_io import write_packing

    folder = root / f"seed{seed}"
    if not (folder / "packing.json").is_file():
        generated = random_packing(**{**PARAMS, "seed": seed})
        packing, _ = mesh_packing(generated, workers=1, mesh="each")
        write_packing(packing, folder)
        print(f"generated {folder}", file=sys.stderr)
    return str(folder)


def seed_label(seed) -> str:
    """The packing's name in the rows: ``default``, the seed, or a given folder's name."""
    return Path(seed).name if isinstance(seed, str) and "/" in seed else str(seed)


def row_path(out: Path, seed, name: str) -> Path:
    return out / f"seed{seed_label(seed)}_{name}.json"


def run_seeds(seeds: list, runs: list, root: Path, out: Path, threads: int | None, to_density: float,
              loading_of: str | None = DEFAULT_RUN) -> None:
    """Every run on every packing, one at a time; each row saved as it finishes, rows there kept.
    ``loading_of``: every other run on a packing takes that run's loading time (``duration_s`` of
    its row, run first if missing), so that the runs differ in their increment and springs only
    (the default loading time grows with the mass-scaled cell's wave transit, which depends on the
    target increment: 0-7 % on these packings); a row there made at another loading time is moved
    to ``out``/OWN_LOADING and run again. None: each run at its own default loading time."""
    out.mkdir(parents=True, exist_ok=True)
    for seed in seeds:
        folder = packing_folder(seed, root)
        duration = None
        order = ([loading_of] if loading_of else []) + [n for n in runs if n != loading_of]
        for name in order:
            path = row_path(out, seed, name)
            base = {} if folder is None else {"packing": folder}
            if duration is not None:
                base["duration"] = duration
            if path.is_file():
                kept = json.loads(path.read_text())
                if duration is None or abs(kept["duration_s"] / duration - 1.0) <= SAME_LOADING_RTOL:
                    duration = kept["duration_s"] if name == loading_of else duration
                    continue
                (out / OWN_LOADING).mkdir(exist_ok=True)
                path.rename(out / OWN_LOADING / path.name)
            if name == loading_of and name not in runs:
                raise SystemExit(f"--loading-of {name} is not among --runs and has no row on packing {seed}")
            row = run(name, to_density, threads, base or None)
            if name == loading_of:
                duration = row["duration_s"]
            row["packing"] = folder if folder is not None else DEFAULT_PACKING
            row["packing_seed"] = seed if isinstance(seed, int) else seed_label(seed)
            path.write_text(json.dumps(row, indent=1))
            print(f"{path}: steps {row['steps']}, CPU {row['cpu_s']:.1f} s, Sigma_a {row['sigma_a_MPa']}",
                  file=sys.stderr)


def read_rows(spec: str) -> list:
    """Rows from a folder of seedS_RUN.json files or comma-separated files."""
    paths = sorted(Path(spec).glob("seed*_*.json")) if Path(spec).is_dir() else [Path(p) for p in spec.split(",") if p]
    rows = []
    for p in paths:
        saved = json.loads(p.read_text())
        rows.extend(saved if isinstance(saved, list) else [saved])
    return rows


def _packing_order(seed: str) -> tuple:
    """The embedded default first, then the seeds in numeric order, then other packings by name."""
    if seed == DEFAULT_PACKING:
        return (0, 0, "")
    return (1, int(seed), "") if seed.isdigit() else (2, 0, seed)


def _verdict(mean: float, se: float) -> str:
    if abs(mean) + SE_MARGIN * se <= TOLERANCE:
        return "met"
    if abs(mean) - SE_MARGIN * se > TOLERANCE:
        return "not met"
    return "undecided"


def compare(rows: list, candidate: str, reference: str) -> dict:
    """The paired comparison of ``candidate`` with ``reference`` over the packings with both rows
    (the module docstring): per density n, the mean and SE of d, the mean curves' difference and
    its SE, the verdict; the per-packing differences."""
    by = {}
    for r in rows:
        by.setdefault(str(r.get("packing_seed", DEFAULT_PACKING)), {})[r["run"]] = r
    seeds = sorted((s for s, runs in by.items() if candidate in runs and reference in runs), key=_packing_order)
    out = {"candidate": candidate, "reference": reference, "packings": seeds, "rule": VERDICT_RULE,
           "per_packing": {}, "densities": {}}
    for d in (f"{x:g}" for x in DENSITIES):
        pairs = [(by[s][candidate]["sigma_a_MPa"][d], by[s][reference]["sigma_a_MPa"][d]) for s in seeds
                 if d in by[s][candidate]["sigma_a_MPa"] and d in by[s][reference]["sigma_a_MPa"]]
        n = len(pairs)
        if n < 2:
            continue
        c, r = np.array(pairs).T
        diff = c / r - 1.0
        mean, se = float(diff.mean()), float(diff.std(ddof=1) / math.sqrt(n))
        ratio = float(c.mean() / r.mean())
        ratio_se = float(np.std(c - ratio * r, ddof=1) / math.sqrt(n) / r.mean())
        out["densities"][d] = {"n": n, "mean_rel_diff": mean, "se": se, "sd": float(diff.std(ddof=1)),
                               "mean_curves_rel_diff": ratio - 1.0, "mean_curves_se": ratio_se,
                               "candidate_mean_MPa": float(c.mean()), "reference_mean_MPa": float(r.mean()),
                               "verdict": _verdict(mean, se)}
    for s in seeds:
        a, b = by[s][candidate]["sigma_a_MPa"], by[s][reference]["sigma_a_MPa"]
        out["per_packing"][s] = {d: a[d] / b[d] - 1.0 for d in b if d in a}
    verdicts = [v["verdict"] for v in out["densities"].values()]
    out["verdict"] = ("met" if verdicts and all(v == "met" for v in verdicts) else
                      "not met" if "not met" in verdicts else "undecided")
    return out


def table(rows: list) -> str:
    """One line per row: packing, run, elements, steps, CPU, Sigma_a, ALLKE/ALLIE, contact mass."""
    lines = [f"{'packing':>8} {'run':>24} {'tets':>6} {'steps':>6} {'CPU s':>6}  Sigma_a at "
             + " / ".join(f"{d:g}" for d in DENSITIES) + " (MPa)   ALLKE/ALLIE  contact mass"]
    for r in sorted(rows, key=lambda r: (_packing_order(str(r.get("packing_seed", DEFAULT_PACKING))), r["run"])):
        sig = " / ".join(f"{v:.2f}" for v in r["sigma_a_MPa"].values())
        ke = r.get("max_ke_ie_ratio")
        cm = r.get("contact_added_mass_max")
        lines.append(f"{str(r.get('packing_seed')):>8} {r['run']:>24} {r['elements']:>6} {r['steps']:>6} "
                     f"{r.get('cpu_s', float('nan')):>6.1f}  {sig}   "
                     f"{'' if ke is None else f'{100 * ke:.2f} %':>8}  {'' if cm is None else f'{cm:.2f}x'}")
    return "\n".join(lines)


def report(cmp: dict) -> str:
    lines = [f"{cmp['candidate']} against {cmp['reference']} over {len(cmp['packings'])} packings "
             f"({', '.join(cmp['packings'])}):"]
    for s, diff in cmp["per_packing"].items():
        lines.append(f"  {s:>8}: " + " / ".join(f"{100 * e:+.2f}" for e in diff.values()) + " %")
    for d, v in cmp["densities"].items():
        lines.append(f"  rho {d}: paired difference mean {100 * v['mean_rel_diff']:+.2f} % +- {100 * v['se']:.2f} % (SE; "
                     f"SD {100 * v['sd']:.2f} %, n {v['n']}); mean curves {v['reference_mean_MPa']:.3f} -> "
                     f"{v['candidate_mean_MPa']:.3f} MPa, {100 * v['mean_curves_rel_diff']:+.2f} % +- "
                     f"{100 * v['mean_curves_se']:.2f} %: {v['verdict']}")
    lines.append(f"  verdict at {100 * TOLERANCE:g} %: {cmp['verdict']} ({cmp['rule']})")
    return "\n".join(lines)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", help="packings to run: 'default' (embedded) and seeds, ranges A-B, comma-separated")
    ap.add_argument("--packings", default="packings", help="folder of the generated packings (seedS/ each)")
    ap.add_argument("--runs", help=f"runs on each packing (default: {DEFAULT_RUN} and its own reference)")
    ap.add_argument("--out", help="folder for the rows (one JSON per packing and run; rows there are kept)")
    ap.add_argument("--rows", help="rows to compare: a folder of seedS_RUN.json or comma-separated files "
                    "(default: --out)")
    ap.add_argument("--pair", action="append", help="CANDIDATE:REFERENCE to compare (repeatable; default "
                    f"{DEFAULT_RUN}:{own_reference(DEFAULT_RUN)})")
    ap.add_argument("--loading-of", default=DEFAULT_RUN, help="every other run on a packing takes this run's "
                    "loading time (default: the shipped default run's); 'own': each run its own default")
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--to-density", type=float, default=0.85)
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args()
    runs = args.runs.split(",") if args.runs else [DEFAULT_RUN, own_reference(DEFAULT_RUN)]
    if args.seeds:
        if not args.out:
            raise SystemExit("--seeds needs --out (the rows' folder)")
        run_seeds(parse_seeds(args.seeds), runs, Path(args.packings), Path(args.out), args.threads, args.to_density,
                  None if args.loading_of == "own" else args.loading_of)
    source = args.rows or args.out
    if not source:
        raise SystemExit("nothing to compare: give --rows or --seeds with --out")
    rows = read_rows(source)
    pairs = [tuple(p.split(":", 1)) for p in args.pair] if args.pair else [(DEFAULT_RUN, own_reference(DEFAULT_RUN))]
    comparisons = [compare(rows, c, r) for c, r in pairs]
    if args.json:
        print(json.dumps({"comparisons": comparisons, "rows": rows}, indent=1))
        return
    print(table(rows))
    for cmp in comparisons:
        print(report(cmp))


if __name__ == "__main__":
    main()
