"""`mpfem calibrate hardening`: the inverse problem (hardening table from a die curve)."""

import json
import subprocess
import sys

import numpy as np
import pytest

from mpfem.compaction.hardening import (ACCEPT_MAX_REL_ERROR, CompactionForward, ForwardRun, TargetCurve,
                                        identify_hardening, read_target, strain_axis)
from mpfem.errors import InputError

RHO0 = 0.5


class AnalyticDie:
    """A cheap stand-in for an MPFEM run: 50 'elements' whose plastic strain grows as
    c_j ln(rho/rho0), and an axial stress G(rho) times their mean yield stress. Like the die, the
    stress is proportional to a uniform scaling of the table and each row matters only where
    the elements' strains pass it."""

    E = 1300.0

    def __init__(self):
        self.c = np.linspace(0.05, 2.0, 50)
        self.rd = np.linspace(RHO0, 0.92, 200)
        self.calls = 0

    def curve(self, table):
        t = np.asarray(table)
        eps = self.c[None, :] * np.log(self.rd / RHO0)[:, None]
        mean_sy = np.interp(eps, t[:, 0], t[:, 1]).mean(axis=1)
        return 3.0 * (self.rd - RHO0) / (1.02 - self.rd) * mean_sy

    def __call__(self, tables, done=None):
        out = []
        for k, t in enumerate(tables):
            self.calls += 1
            run = ForwardRun(self.rd, self.curve(t), 0.5 * self.curve(t), self.c * np.log(self.rd[-1] / RHO0))
            out.append(run)
            if done:
                done(k, run)
        return out


def analytic_target(model, table, n=40):
    rd = np.linspace(0.51, 0.9, n)
    return TargetCurve(rd, np.interp(rd, model.rd, model.curve(table)))


def test_method_recovers_a_five_row_table_of_an_analytic_die_model():
    """A table on the model's own strain axis is recovered from its curve (from just above
    rho0): rms misfit below GOAL_RMS = 0.5 %, every row within 5 %. The model is exact, so the
    error left is the stopping rule's: at 0.5 % rms misfit a row is pinned only to a few
    percent (the first row least, few elements stay near zero strain; measured 3 %), and a
    target that starts at 0.55 leaves sigma_0 40 % off at 0.3 % misfit (docs/fit.md, limits)."""
    model = AnalyticDie()
    eps = strain_axis(model.c * np.log(model.rd[-1] / RHO0), 5)
    true = np.column_stack([eps, [30.0, 45.0, 70.0, 90.0, 100.0]])
    lines = []
    fit = identify_hardening(analytic_target(model, true), model, rows=5, progress=lines.append)
    assert fit.status == "converged"
    assert fit.rms_rel_error <= 0.005 and fit.max_rel_error <= ACCEPT_MAX_REL_ERROR
    t = np.asarray(fit.hardening)
    assert np.allclose(t[:, 0], eps)
    assert np.all(np.diff(t[:, 1]) >= 0)
    np.testing.assert_allclose(t[:, 1], true[:, 1], rtol=0.05)
    assert fit.runs == model.calls == len(lines) and fit.runs <= 25
    assert lines[0].startswith("run   1") and "rms" in lines[0] and " s" in lines[0]


def test_a_warm_start_at_the_goal_costs_no_jacobian():
    """Started from the table that made the target (the identification rerun warm from the
    shipped table on unchanged physics): the warm start's two runs (the table, then the same
    table scaled by 1 and put on its own axis) meet GOAL_RMS and the fit stops there, with no
    finite-difference Jacobian of 5 more runs."""
    model = AnalyticDie()
    eps = strain_axis(model.c * np.log(model.rd[-1] / RHO0), 5)
    true = np.column_stack([eps, [30.0, 45.0, 70.0, 90.0, 100.0]])
    fit = identify_hardening(analytic_target(model, true), model, rows=5, initial=true)
    assert fit.status == "converged" and fit.rms_rel_error <= 0.005
    assert fit.runs == model.calls == 2
    np.testing.assert_allclose(np.asarray(fit.hardening), true, rtol=1e-9)


def test_method_with_fixed_yield_keeps_it():
    model = AnalyticDie()
    eps = strain_axis(model.c * np.log(model.rd[-1] / RHO0), 3)
    true = np.column_stack([eps, [30.0, 60.0, 80.0]])
    fit = identify_hardening(analytic_target(model, true), model, rows=3, yield_stress=30.0)
    assert fit.hardening[0][1] == pytest.approx(30.0, rel=1e-12)
    np.testing.assert_allclose(np.asarray(fit.hardening)[:, 1], true[:, 1], rtol=0.05)


def test_unreachable_curve_is_refused():
    """Stresses 100x those of a 40 MPa particle ask for a yield stress over E/5: an InputError
    before any fit, not a bad fit reported as good."""
    model = AnalyticDie()
    eps = strain_axis(model.c * np.log(model.rd[-1] / RHO0), 2)
    target = analytic_target(model, np.column_stack([eps, [4000.0, 6000.0]]))
    with pytest.raises(InputError, match="elastic"):
        identify_hardening(target, model, rows=2)
    assert model.calls == 1


def test_a_fit_that_misses_is_reported_as_failed():
    """A curve with a kink no monotone table of the model can follow: status failed, the max
    misfit above the acceptance threshold."""
    model = AnalyticDie()
    rd = np.linspace(0.55, 0.9, 25)
    stress = np.where(rd < 0.75, 5.0 * (rd - 0.5), 200.0 * (rd - 0.74))
    fit = identify_hardening(TargetCurve(rd, stress), model, rows=2, max_runs=15)
    assert fit.status == "failed" and fit.max_rel_error > ACCEPT_MAX_REL_ERROR


@pytest.mark.parametrize("rows, match", [
    ("relative_density,axial_stress\n0.6,1\n0.5,2\n", "increase"),
    ("relative_density,axial_stress\n0.6,1\n700,2\n", "kg/m"),
    ("relative_density,axial_stress\n0.6,10\n0.7,20\n0.8,5\n", "rises with density"),
    ("density,stress\n0.6,1\n0.7,2\n", "no column"),
])
def test_bad_target_files_give_input_errors(tmp_path, rows, match):
    f = tmp_path / "t.csv"
    f.write_text(rows)
    with pytest.raises(InputError, match=match):
        read_target(f)


def test_target_below_the_packing_density_is_refused():
    with pytest.raises(InputError, match="initial"):
        TargetCurve([0.4, 0.6], [1.0, 2.0]).check_reachable(0.45)


# -- with MPFEM runs ------------------------------------------------------------------------------
#: The smallest MPFEM setting that shows hardening: one J2 cube filling its closed die (rd0 = 1),
#: squeezed past full density by its elastic compression; uniform, so every element reaches the
#: same plastic strain. The walls are stiff (scale 100) so the curve is the material's.
CUBE_TRUE = ((0.0, 20.0), (0.04, 32.0))
CUBE_CONFIG = """[material]
E = 1300.0
nu = 0.35
density = 1.48e-9
[contact]
friction = 0.0
wall_penalty_scale = 100.0
[solver]
mass_scaling = "none"
[output]
history_every = 10
[[step]]
path = "closed-die"
duration = 2e-5
"""

def cube_spec(hardening=CUBE_TRUE, **kw):
    from mpfem.compaction import CompactionSpec

    return CompactionSpec(path="closed-die", E=1300.0, nu=0.35, density=1.48e-9, hardening=hardening, friction=0.0,
                          duration=2e-5, mass_scaling=None, history_every=10, wall_penalty_scale=100.0, **kw)


def mpfem_target(spec, packing, rd):
    """The target: the curve MPFEM computes with the true table, and the plastic strains it reaches."""
    from mpfem.compaction import CompactionTest

    run = CompactionTest(spec, packing=packing).run()
    eqps = np.concatenate([sv[:, 6] for sv in run.result.state.statevars if sv is not None])
    m = run.macro
    return TargetCurve(rd, np.interp(rd, m["relative_density"], m["Sigma_a"])), eqps


def table_error(fit_table, true_table, eps_reached):
    """Largest relative difference of two tables over the plastic strains [0, eps_reached]."""
    e = np.linspace(0.0, eps_reached, 50)
    f, t = np.asarray(fit_table), np.asarray(true_table)
    a, b = np.interp(e, f[:, 0], f[:, 1]), np.interp(e, t[:, 0], t[:, 1])
    return float(np.max(np.abs(a - b) / b))


@pytest.fixture(scope="module")
def cube_packing(tmp_path_factory):
    from mpfem.mesh.packing_io import write_packing

    from .test_compaction import cube_cell

    folder = tmp_path_factory.mktemp("cube")
    write_packing(cube_cell(divisions=2), folder)
    return folder


def test_recovers_a_two_row_table_from_an_mpfem_cube_curve():
    """Issue criteria: curve misfit <= 2 % and the table within 10 % over the plastic strains
    the true run reached (here measured: rms 0.1 %, table 0.5 %, 16 runs of 0.2 s)."""
    from .test_compaction import cube_cell

    packing = cube_cell(divisions=2)
    target, eqps = mpfem_target(cube_spec(to_strain=0.044),
                                packing, np.linspace(1.002, 1.045, 30))
    fit = identify_hardening(target, CompactionForward(cube_spec(), packing=packing, workers=1), rows=2)
    assert fit.status == "converged"
    assert fit.rms_rel_error <= 0.02
    assert table_error(fit.hardening, CUBE_TRUE, float(eqps.max())) <= 0.10
    assert fit.runs == len(fit.history) and fit.wall_s > 0


def test_the_true_table_through_the_forward_model_is_the_run_that_made_the_target():
    """Another code path: ``CompactionTest`` run to an axial strain (the job ``mpfem compact``
    makes) gives the target; the forward model, asked for the target's densities, runs to the
    target's last density and no further, so with the true table it repeats that run: the same
    curve to 1e-9 (round-off in the end strain, ln of the density ratio, only). A run past the
    end would follow another smooth strain history: on the 8-granule packing a margin of 0.005
    in density moved the true table's curve off its own target by rms 1.47 %, max 6.5 %, with
    selective mass scaling (docs/fit.md), and the five-row round trip stalled on it."""
    from mpfem.compaction import CompactionTest

    from .test_compaction import cube_cell

    packing = cube_cell(divisions=2)
    m = CompactionTest(cube_spec(to_strain=0.044), packing=packing).run().macro
    rd = np.linspace(1.002, float(m["relative_density"][-1]), 30)
    target = TargetCurve(rd, np.interp(rd, m["relative_density"], m["Sigma_a"]))
    forward = CompactionForward(cube_spec(), packing=packing, workers=1)
    forward.prepare(target)
    run = forward([np.asarray(CUBE_TRUE)])[0]
    assert run.relative_density[-1] == pytest.approx(rd[-1], rel=1e-12)
    np.testing.assert_allclose(run.at(rd), target.axial_stress, rtol=1e-9)


def write_target(path, target):
    rows = "".join(f"{r:.6g},{s:.6g}\n" for r, s in zip(target.relative_density, target.axial_stress))
    path.write_text("relative_density,axial_stress\n" + rows)
    return path


def test_cli_json_has_the_documented_keys_and_writes_the_table_files(cube_packing, tmp_path):
    """`mpfem calibrate hardening --json` on the cube: exactly the documented keys plus status,
    one progress line per run on stderr, and hardening.toml that TOML reads back as
    [material] hardening, hardening.csv and fit.png."""
    import tomllib

    from .test_compaction import cube_cell

    target, _ = mpfem_target(cube_spec(to_strain=0.044), cube_cell(divisions=2), np.linspace(1.002, 1.045, 30))
    config = tmp_path / "cube.toml"
    config.write_text(CUBE_CONFIG)
    out = tmp_path / "fit"
    proc = subprocess.run([sys.executable, "-m", "mpfem", "calibrate", "hardening",
                           str(write_target(tmp_path / "t.csv", target)), "--packing", str(cube_packing),
                           "--config", str(config), "--rows", "2", "--workers", "1", "--out", str(out), "--json"],
                          capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, proc.stderr
    fit = json.loads(proc.stdout)
    assert set(fit) == {"hardening", "rms_rel_error", "max_rel_error", "runs", "wall_s", "curve", "status"}
    assert fit["status"] == "converged" and fit["rms_rel_error"] <= 0.02
    assert set(fit["curve"][0]) == {"relative_density", "axial_stress_target", "axial_stress_fit"}
    assert len(fit["curve"]) == 30 and len(fit["hardening"]) == 2
    assert sum(line.startswith("run ") for line in proc.stderr.splitlines()) == fit["runs"]
    toml = tomllib.loads((out / "hardening.toml").read_text())
    assert np.allclose(toml["material"]["hardening"], fit["hardening"], rtol=1e-5)
    csv = np.loadtxt(out / "hardening.csv", delimiter=",", skiprows=1)
    assert np.allclose(csv, fit["hardening"], rtol=1e-5)
    assert (out / "fit.png").stat().st_size > 0


def test_cli_unreachable_curve_exits_2_with_one_line(cube_packing, tmp_path):
    """Stresses 100x the cube's: the scale asks for a yield stress of the order of E; InputError
    after the first run, exit 2, one line."""
    from .test_compaction import cube_cell

    target, _ = mpfem_target(cube_spec(to_strain=0.044), cube_cell(divisions=2), np.linspace(1.002, 1.045, 30))
    target.axial_stress *= 100.0
    config = tmp_path / "cube.toml"
    config.write_text(CUBE_CONFIG)
    proc = subprocess.run([sys.executable, "-m", "mpfem", "calibrate", "hardening",
                           str(write_target(tmp_path / "t.csv", target)), "--packing", str(cube_packing),
                           "--config", str(config), "--rows", "2", "--workers", "1", "--out", str(tmp_path / "o")],
                          capture_output=True, text=True, timeout=600)
    assert proc.returncode == 2
    errors = [ln for ln in proc.stderr.splitlines() if not ln.startswith("run ")]
    assert len(errors) == 1 and "elastic" in errors[0], proc.stderr


def test_config_is_the_compaction_file_with_one_step(tmp_path):
    """The compaction file's keys reach the runs' spec (the step's end is the target's); an
    unknown key or a programme of several steps is refused."""
    from mpfem.compaction.hardening import spec_from_config

    f = tmp_path / "c.toml"
    f.write_text(CUBE_CONFIG + "to_density = 0.8\n")
    spec = spec_from_config(f, path="iso")
    assert (spec.E, spec.friction, spec.wall_penalty_scale, spec.duration, spec.path) == (1300.0, 0.0, 100.0, 2e-5, "iso")
    f.write_text("[material]\nyoung = 3.0\n")
    with pytest.raises(InputError, match="young"):
        spec_from_config(f)
    f.write_text('[[step]]\nto_density = 0.8\n[[step]]\nunload = true\n')
    with pytest.raises(InputError, match="one loading step"):
        spec_from_config(f)


#: A known 5-row law for the packing test (the shape of the thesis's: fast early hardening).
PACKING_TRUE = ((0.0, 30.0), (0.05, 40.0), (0.15, 55.0), (0.3, 70.0), (0.6, 85.0))


@pytest.mark.slow
def test_recovers_a_five_row_table_from_an_mpfem_packing_curve():
    """Eight granules (the seeded packing of test_compaction), closed die 0.40 -> 0.65 with the
    compaction defaults and a known 5-row table: the fit from the shipped initial shape reaches
    rms misfit <= 2 % and the table agrees within 10 % over the plastic strains the true run
    reached (up to their 95 % quantile, the table's last row by EPS_QUANTILE; past it a few
    contact elements only). Two worker processes."""
    from mpfem.compaction import CompactionSpec
    from mpfem.mesh.packing import mesh_packing, random_packing

    packing, _ = mesh_packing(random_packing(8, seed=1, radius=0.3), size=0.2)
    forward = CompactionForward(CompactionSpec(path="closed-die"), packing=packing, workers=2)
    target, eqps = mpfem_target(CompactionSpec(path="closed-die", to_density=0.65, hardening=PACKING_TRUE),
                                packing, np.linspace(forward.rd0 + 0.03, 0.65, 30))
    try:
        fit = identify_hardening(target, forward, rows=5, progress=print)  # shown with -s
    finally:
        forward.close()
    assert fit.status == "converged"
    assert fit.rms_rel_error <= 0.02
    assert table_error(fit.hardening, PACKING_TRUE, float(np.quantile(eqps, 0.95))) <= 0.10


def test_thesis_target_agrees_with_the_appendix_cauchy_columns():
    """The --thesis target (Kirchhoff columns / J) against the Appendix's own Cauchy columns
    (sigma_h + 2 sigma_e / 3), an independent path through the table: within 4 %, the
    Appendix's own disagreement on closed die (sigma_e drifts 0.7-2.7 % low, line 3's sigma_h
    is 10 % off; docs/fit.md)."""
    from mpfem.compaction.hardening import thesis_closed_die_target
    from mpfem.post.equal_work import paths_from_table, thesis_appendix_path

    t = thesis_closed_die_target()
    die = paths_from_table(thesis_appendix_path(), solid_density=1.48e-9)["Closed die"]
    assert t.relative_density.size == 11
    assert t.relative_density[0] == pytest.approx(1015.55 / 1480.0) and t.relative_density[-1] > 1.0
    np.testing.assert_allclose(t.axial_stress, die["Sigma_h"] + 2.0 * die["Sigma_e"] / 3.0, rtol=0.04)


def test_cli_needs_a_target_or_thesis_not_both(tmp_path):
    from mpfem.cli import main

    assert main(["calibrate", "hardening"]) == 2
    f = tmp_path / "t.csv"
    f.write_text("relative_density,axial_stress\n0.6,1\n0.7,2\n")
    assert main(["calibrate", "hardening", str(f), "--thesis"]) == 2


def test_density_range_keeps_the_rows_inside_it():
    """``--density-range LO,HI`` (``TargetCurve.within``): the rows with LO <= rd <= HI of the
    thesis target (0.686 ... 1.006), counted by hand from the Appendix's closed-die densities
    (1015.55 ... 1427.185 kg/m^3 / 1480 for 0.68-0.97: 9 rows); fewer than two is an InputError."""
    from mpfem.cli import main
    from mpfem.compaction.hardening import thesis_closed_die_target

    t = thesis_closed_die_target()
    cut = t.within(0.68, 0.97)
    assert cut.relative_density.size == 9
    assert cut.relative_density[-1] == pytest.approx(1427.185 / 1480.0)
    np.testing.assert_array_equal(cut.axial_stress, t.axial_stress[:9])
    with pytest.raises(InputError, match="density-range"):
        t.within(0.70, 0.72)
    assert main(["calibrate", "hardening", "--thesis", "--density-range", "0.7"]) == 2
