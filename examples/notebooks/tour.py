# %% [markdown]
# # A tour of mpfem: from a granule to a constitutive law
#
# This notebook walks through the chain of the thesis on a small packing, in a few minutes:
# calibrate a granule (ch. 3), generate and mesh a packing (ch. 5), compact it along three strain
# paths (ch. 6), reduce the runs to macroscopic measures and the equal-work table (ch. 7.1) and fit
# the Cocks–Sinka ellipse (ch. 7.2). Units: mm, N, MPa, t/mm³, s, mJ.
#
# `MPFEM_EXAMPLES_QUICK=0` gives a finer packing and higher densities; the default is the quick
# tour (coarse granules, relative density 0.75). `examples/notebooks/tour.py` is this notebook as a script.

# %%
import os
import time
from pathlib import Path

import numpy as np

QUICK = os.environ.get("MPFEM_EXAMPLES_QUICK", "1").strip().lower() not in ("0", "false", "no")
OUT = Path("mpfem-out") / "tour"
OUT.mkdir(parents=True, exist_ok=True)
t_start = time.perf_counter()
print("quick" if QUICK else "full", "tour; outputs in", OUT.resolve())

# %% [markdown]
# ## 1. Calibrate a granule (thesis ch. 3)
# A synthetic elastic curve of an MCC granule (R = 0.45 mm, E = 1500 MPa, ν = 0.35) with noise;
# Hertz's law (eq. 3-4) gives E back, and the break force of 12 N gives σy by eq. 3-6.

# %%
from mpfem.fit import analyse_breakage, fit_hertz, hertz_approach

rng = np.random.default_rng(0)
F = np.linspace(0.2, 8.0, 100)
d = hertz_approach(F, 0.45, 1500.0, 0.35) + rng.normal(0.0, 3e-4, F.size)
hertz = fit_hertz(d, F, radius=0.45, nu=0.35)
d_break = np.linspace(0.0, 0.12, 200)
F_break = np.where(d_break <= 0.09, 12.0 * (d_break / 0.09) ** 1.5, 7.0)
breakage = analyse_breakage(d_break[1:], F_break[1:], 0.45, hertz.E, 0.35)
print(f"E = {hertz.E:.0f} ± {hertz.E_std:.0f} MPa; "
      f"break at {breakage.break_force:.1f} N -> sigma_y = {breakage.sigma_y:.1f} MPa")
tour = {"E": hertz.E, "sigma_y": breakage.sigma_y}

# %% [markdown]
# ## 2. A packing and its meshes (thesis ch. 5)
# Eight rough granules in a box, compressed to jamming without overlaps, one tet mesh each. From a CT
# scan the same `Packing` comes out of `mpfem mesh scan.tif` (see `examples/ch5_ct_to_mesh.py`).

# %%
from mpfem.mesh.packing import mesh_packing, random_packing
from mpfem.mesh.packing_io import write_packing

generated = random_packing(8, seed=1, subdivisions=1 if QUICK else 2)
packing, meshed = mesh_packing(generated, workers=1)
packing_file = write_packing(packing, OUT / "packing")
print(f"{packing.n_particles} particles, box {np.round(packing.box_max - packing.box_min, 3)} mm, "
      f"relative density {packing.relative_density:.3f}")
print(" id  volume mm^3  r_eq mm  tets  min quality")
for p, m in zip(packing.particles, meshed):
    print(f" {p.id:2d}  {p.volume:11.4f}  {p.radius:7.3f}  {m.mesh.n_tets:4d}  {m.quality.min_radius_ratio:.3f}")
tour["particles"] = packing.n_particles

# %% [markdown]
# ## 3. Compaction along three strain paths (thesis ch. 6, 7.1)
# The Table 6-2 particle (E = 1300 MPa, σy = 40 MPa with hardening, friction 0.2) in six rigid
# walls: closed die (SR = 0), SR = 1/3 and isostatic (SR = 1), each to the same relative density.

# %%
from mpfem.compaction import CompactionSpec, CompactionTest

target = 0.75 if QUICK else 0.85
runs = {}
for path in ("closed-die", "SR 1/3", "iso"):
    res = CompactionTest(CompactionSpec(path=path, to_density=target), packing=packing).run()
    runs[res.path_name] = res
    s = res.summary
    print(f"{res.path_name:10s} {s['steps']} steps, {s['wall_s']:.1f} s, rd {s['relative_density_final']:.3f}, "
          f"axial stress {s['axial_stress_final']:.1f} MPa, energy balance {100 * s['energy_balance_error']:.3f} %")
tour["energy_balance_error"] = max(r.summary["energy_balance_error"] for r in runs.values())
tour["relative_density_final"] = {k: r.summary["relative_density_final"] for k, r in runs.items()}

# %% [markdown]
# ## 4. Macroscopic measures and the equal-work table (`mpfem.post`)
# Each run's `macro` holds Hencky strains, Cauchy and Kirchhoff stresses, work and complementary
# work per unit initial volume (`box_measures`). `equal_work_table` samples all paths at common
# levels of complementary work: the layout of the thesis's Appendix.

# %%
from mpfem.post import equal_work_table, write_equal_work_table

paths = {name: r.macro for name, r in runs.items()}
reach = min(float(m["complementary_work"][-1]) for m in paths.values())
levels = [round(float(x), 3) for x in np.linspace(0.25, 0.9, 4) * reach]
rows = equal_work_table(paths, levels, solid_density=1.48e-9)
table = write_equal_work_table(OUT / "cwd_table.csv", rows)
print("levels (MJ/m^3):", levels)
for r in rows:
    print(f"  {r['test']:10s} cwd {r['cwd']:7.3f}  T_h {r['T_kh']:7.2f}  T_e {r['T_ke']:7.2f} MPa  "
          f"density {r['density']:.0f} kg/m^3")
tour["table_rows"] = len(rows)

# %% [markdown]
# ## 5. The Cocks–Sinka ellipse (thesis ch. 7.2)
# ψ = (T_e/B)² + ((T_h − C)/A)² − 1 with A, B, C functions of the complementary work. Three
# paths give three points per contour, as many as a free ellipse has parameters, so the fit is
# started from the thesis's printed set: the relative radial error also tends to zero for ever
# larger ellipses through the origin (A = C -> infinity), and the default start can run off there.

# %%
from mpfem.fit import THESIS_PARAMETERS, fit_cocks_sinka, load_cocks_sinka_data
from mpfem.fit.plot import plot_cocks_sinka

data = load_cocks_sinka_data(table)
params, report = fit_cocks_sinka(data, initial=THESIS_PARAMETERS)
print(report.format("Cocks-Sinka fit of the tour's three paths"))
png = plot_cocks_sinka(OUT / "cocks_sinka.png", params, data)
tour["rms_radial_error"] = report.rms_radial_error
tour["wall_s"] = time.perf_counter() - t_start
print(f"plot: {png}; the tour took {tour['wall_s']:.0f} s")
