"""The compaction file: --print-config round trip, command-line overrides, bad keys, a
load-unload-reload programme through the CLI, and the limits a run reports."""

import json
import subprocess
import sys

import pytest

from mpfem.cli import build_parser, main
from mpfem.compaction import CompactionSpec, CompactionTest
from mpfem.compaction._cli import CLI_CHECKPOINT_EVERY, spec_kwargs
from mpfem.compaction.config import FIELDS, read_config
from mpfem.errors import InputError, InstabilityError
from mpfem.mesh.packing_io import write_packing

from .test_compaction import cube_cell


def _spec(argv):
    args = build_parser().parse_args(["compact", *argv])
    kwargs, _ = spec_kwargs(args)
    kwargs.setdefault("checkpoint_every", CLI_CHECKPOINT_EVERY)
    return CompactionSpec(**kwargs)


def test_print_config_reads_back_as_the_defaults(tmp_path, capsys):
    """The printed file is valid TOML, sets every field the file can set, and read back gives
    exactly the run `mpfem compact` makes without options."""
    assert main(["compact", "--print-config"]) == 0
    text = capsys.readouterr().out
    f = tmp_path / "defaults.toml"
    f.write_text(text)
    for table, key in FIELDS:
        assert f"\n{key} =" in text or f"\n# {key} =" in text, (table, key)
    assert _spec(["--config", str(f)]) == _spec([]) == CompactionSpec(checkpoint_every=CLI_CHECKPOINT_EVERY)


PROGRAMME = """
[material]
model = "j2"
E = 1500.0
nu = 0.35
density = 1.48e-9
hardening = [[0.0, 1.0e6]]
[contact]
friction = 0.0
wall_penalty_scale = 100.0
[solver]
mass_scaling = "none"
[output]
history_every = 10
checkpoint_every = 0
[[step]]
path = "closed-die"
to_strain = 0.01
duration = 2e-5
[[step]]
unload = true
duration = 2e-5
[[step]]
path = "closed-die"
to_stress = 10.0
duration = 1e-4
"""


def test_command_line_options_override_the_file(tmp_path):
    f = tmp_path / "c.toml"
    f.write_text(PROGRAMME)
    spec = _spec(["--config", str(f)])
    assert spec.friction == 0.0 and spec.mass_scaling is None and len(spec.steps) == 3
    assert spec.steps[1] == {"unload": True, "duration": 2e-5}
    spec = _spec(["--config", str(f), "--friction", "0.3", "--mass-scaling", "factor=4", "--element", "tet4"])
    assert (spec.friction, spec.mass_scaling, spec.element) == (0.3, {"factor": 4.0}, "tet4")
    # a target on the command line replaces the programme by one step along the file's path
    spec = _spec(["--config", str(f), "--to-stress", "50"])
    assert spec.steps is None and spec.path == "closed-die" and spec.to_stress == 50.0 and spec.to_strain is None


@pytest.mark.parametrize("text, key", [
    ("[material]\nEE = 3.0\n", "material.EE"),
    ("[solver]\ndt_safety = \"fast\"\n", "solver.dt_safety"),
    ("[output]\nhistory_every = 2.5\n", "output.history_every"),
    ("[[step]]\npath = \"closed-die\"\nto_density = 0.9\nspeed = 1\n", "step[0].speed"),
    ("[[step]]\nunload = \"yes\"\n", "step[0].unload"),
    ("[[step]]\npath = \"closed-die\"\nto_density = 0.9\n[[step]]\nunload = true\nto_stress = 3.0\n", "step[1].unload"),
    ("[cell]\nkind = \"hexagonal\"\n", "cell.kind"),
    ("[[step]]\nunload = true\n", "step[0].unload"),
    ("[walls]\nfriction = 0.1\n", "walls"),
    ("[solver]\nmass_scaling = { dt = 1e-7 }\n", "solver.mass_scaling"),
])
def test_bad_keys_and_types_exit_2_with_one_line_naming_the_key(tmp_path, text, key):
    f = tmp_path / "bad.toml"
    f.write_text(text)
    proc = subprocess.run([sys.executable, "-m", "mpfem", "compact", "--config", str(f)],
                          capture_output=True, text=True, timeout=120)
    assert proc.returncode == 2, proc.stderr
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and f"error: {key}" in lines[0], lines


def test_a_die_cell_on_a_packing_without_a_die_says_so(tmp_path):
    f = tmp_path / "p.toml"
    f.write_text("[cell]\nkind = \"die\"\n")
    with pytest.raises(InputError, match="needs a die packing"):
        CompactionTest(CompactionSpec(**read_config(f)["spec"]), packing=cube_cell())


def test_mass_springs_on_the_periodic_cell_are_refused_not_ignored():
    """The periodic cell's ghost images carry no mass, so it builds geometric springs only: a
    spec asking it for mass-based springs is an InputError naming contact.stiffness (before,
    the key was silently ignored there)."""
    with pytest.raises(InputError, match="contact.stiffness"):
        CompactionSpec(cell="periodic", stiffness="mass")
    CompactionSpec(cell="periodic")  # the default (geometric) is accepted


def test_a_programme_file_runs_load_unload_reload_through_the_cli(tmp_path, capsys):
    """The file's three steps run in one simulation: the summary has one entry per step, the
    springback strain and the unloading modulus of the unloading step at top level, the curve
    rows with the documented columns, and the density measures."""
    packing = tmp_path / "cube"
    write_packing(cube_cell(divisions=2), packing)
    f = tmp_path / "c.toml"
    f.write_text(PROGRAMME.replace("[solver]", f'[cell]\npacking = "{packing}"\n[solver]'))
    out = tmp_path / "run"
    assert main(["compact", "--config", str(f), "--out", str(out), "--json"]) == 0
    s = json.loads(capsys.readouterr().out)
    assert [d["kind"] for d in s["programme"]] == ["load", "unload", "load"]
    assert s["springback_strain"] == s["programme"][1]["springback_strain"] > 0
    assert s["unloading_modulus"] == s["programme"][1]["unloading_modulus"] > 0
    assert s["status"] == "completed" and s["stopped_by"] == "programme completed"
    for key in ("solid_fraction", "overlap_volume_fraction", "wall_penetration_max", "relative_density_final"):
        assert key in s, key
    assert set(s["curve"][0]) == {"axial_strain", "relative_density", "axial_cauchy", "lateral_cauchy",
                                  "axial_kirchhoff", "lateral_kirchhoff"}
    saved = json.loads((out / "summary.json").read_text())
    assert saved["programme"][1]["unloading_curve"][0][1] == pytest.approx(s["programme"][1]["stress_start"], rel=0.05)


def test_a_stress_target_out_of_reach_is_reported_on_the_cli(tmp_path, capsys):
    packing = tmp_path / "cube"
    write_packing(cube_cell(divisions=2), packing)
    assert main(["compact", "--packing", str(packing), "--to-stress", "1000", "--duration", "2e-5",
                 "--mass-scaling", "none", "--out", str(tmp_path / "run"), "--quiet"]) == 0
    out = capsys.readouterr().out
    assert "STOPPED: step[0]" in out and "density cap" in out


def test_an_inverted_element_names_the_particle_the_density_and_the_remedy():
    """The cell rewrites the solver's InstabilityError: the element and its particle stay, the
    relative density of the cell at that moment and the step are added, with the remedies."""
    test = CompactionTest(CompactionSpec(path="closed-die", to_strain=0.1, duration=1e-5), packing=cube_cell())
    err = InstabilityError("inverted or non-finite element", step=120, time=0.5e-5,
                           where="element 7 of part 'particle_000' (global element 7)", cause="turned inside out")
    new = test._inverted(err)
    text = str(new)
    assert "element 7 of part 'particle_000'" in text
    rd = test.programme.density(test.programme.strain(0.5e-5))
    assert f"relative density {rd:.4f}" in text and "step[0]" in text
    assert "finer particle mesh" in text and "does not remesh" in text


def test_a_loading_step_without_a_path_keeps_the_previous_one():
    spec = CompactionSpec(steps=[{"path": "iso", "to_density": 0.6}, {"unload": True}, {"to_stress": 5.0}])
    assert [st.path for st in spec.programme_steps()] == ["iso", None, "iso"]
    assert CompactionSpec(steps=[{"to_density": 0.6}, {"unload": True}]).programme_steps()[0].path == "closed-die"


@pytest.mark.parametrize("argv, mass_scaling, expected", [
    ([], {"target_dt": 2e-7}, True), (["--no-contact-mass-scaling"], {"target_dt": 2e-7}, False),
    (["--mass-scaling", "none"], None, False), (["--mass-scaling", "factor=4"], {"factor": 4.0}, False),
    (["--mass-scaling", "none", "--contact-mass-scaling"], None, True), (["--cell", "periodic"], {"target_dt": 2e-7}, False),
    (["--cell", "periodic", "--contact-mass-scaling"], {"target_dt": 2e-7}, True)])
def test_contact_mass_scaling_is_on_where_the_job_is_mass_scaled_to_a_target(argv, mass_scaling, expected):
    """The issue-15 default (compaction.cell.COMPACTION_CONTACT_MASS_SCALING): selective mass
    scaling on wherever mass scaling has a target increment on the walls and die cells, off on the
    periodic cell (PERIODIC_CONTACT_MASS_SCALING); off with no mass
    scaling or a factor (the model's own inertia asked for); either way when given. A logic test
    of the rule (its physical companions: tests/solver/test_contact_mass.py and the default job's
    figures in docs/performance.md)."""
    spec = _spec(argv)
    assert spec.mass_scaling == mass_scaling
    assert spec.contact_mass_scaling is expected
