"""The diagnostics users read in every run's summary, on the stability scenes: the controlling
element of the stable increment (and its part), the added mass per part, the worst element
quality at the end, the largest penetration, the warnings, and ``mpfem run --strict``."""

import copy
import json

import numpy as np
import pytest

import mpfem
from mpfem.cli import main
from mpfem.errors import InstabilityError
from mpfem.study import stability as S


def _toml(scene: dict) -> str:
    """A TOML rendering of the plain (box-geometry) stability scenes."""
    def value(v):
        if isinstance(v, bool):
            return "true" if v else "false"
        if isinstance(v, str):
            return json.dumps(v)
        if isinstance(v, (list, tuple)):
            return "[" + ", ".join(value(x) for x in v) + "]"
        if isinstance(v, dict):
            return "{ " + ", ".join(f"{k} = {value(x)}" for k, x in v.items()) + " }"
        return repr(float(v)) if isinstance(v, float) else str(v)

    lines = []
    for name, m in scene["material"].items():
        lines.append(f"[material.{name}]")
        lines += [f"{k} = {value(v)}" for k, v in m.items()]
    for key in ("part", "wall"):
        for entry in scene.get(key, []):
            lines.append(f"[[{key}]]")
            lines += [f"{k} = {value(v)}" for k, v in entry.items()]
    for key in ("solver", "output"):
        lines.append(f"[{key}]")
        lines += [f"{k} = {value(v)}" for k, v in scene[key].items()]
    return "\n".join(lines) + "\n"


def test_summary_names_the_flat_element_and_its_part():
    """Two flat tets (dihedral 2.9 deg) control the increment: the summary names one of them,
    with its part, and the worst element quality shows them (< 0.05 against 0.65 elsewhere)."""
    from mpfem.mesh.quality import tet_quality

    run = S.run_case("sliver_elements")
    s = run.result.summary
    mesh = S.sliver_mesh()
    # the two flattened tets of sliver_mesh(), found by their angles (not by the increment)
    flat = np.flatnonzero(tet_quality(mesh.points, mesh.tets)["dihedral"].min(axis=1) < 5.0)
    assert flat.size == 2
    assert s["controlling_element"]["part"] == "cube"
    assert s["controlling_element"]["element"] in flat
    assert s["min_element_quality"] < 0.05


def test_added_mass_per_part_and_its_warning():
    """Mass scaling by a factor 4 adds 300 % of the mass: reported per part and as a warning."""
    result = mpfem.run(S.isochoric_plastic_scene())
    s = result.summary
    assert s["added_mass_per_part"]["cube"] == pytest.approx(3.0, rel=1e-12)
    assert s["added_mass_fraction"] == pytest.approx(3.0, rel=1e-12)
    assert any("mass scaling adds" in w for w in s["warnings"])


def test_soft_contact_reports_its_penetration():
    """Walls at 0.01x the default penalty: the cube sinks ~2 % of its edge into the walls, and the
    summary says so (the default penalty lets in 0.07 %)."""
    soft = mpfem.run(S.wall_penalty_scene(S.SOFT_FACTOR)).summary["max_penetration"]
    default = mpfem.run(S.wall_penalty_scene(1.0)).summary["max_penetration"]
    assert soft > 10 * default
    assert 0.005 < soft < 0.05


class _UnbookedPush:
    """A force on every node along +x (the walls are frictionless: the cube slides) from half the run on (when the squeeze has stored energy,
    so that the blow-up check does not fire) that reports no work: energy the balance cannot
    account for."""

    name = "unbooked"
    force = 0.01  # N per node
    start = 1.0e-5  # s, half the scene's duration

    def bind(self, model):
        pass

    def apply(self, model, state):
        if state.t > self.start:
            state.force[:, 0] += self.force

    def stable_dt(self, model):
        return float("inf")

    def energies(self):
        return {}

    def record(self):
        return {}

    def summary(self):
        return {}


def test_quasi_static_and_energy_warnings():
    """A wall hitting at 0.8 c_d is dynamic (ALLKE/ALLIE > 5 %): warned about; at dt_safety 0.3
    it stays within 1 % of the energy balance (0.13 %; the default 0.9 gives 1.4 % sampled at
    every step, warned about too); a block that starts 0.05 mm inside its base, pushed out within
    1 us (two wave transits; initial_overlap = 'warn'), is dynamic too; a force the bookkeeping
    does not see (work not in ALLWK) breaks the balance by more than 1 %: all are warned about."""
    from mpfem.scene import Scene

    impact = mpfem.run(S.impact_scene()).summary
    assert any(w.startswith("ALLKE/ALLIE") for w in impact["warnings"])
    assert impact["energy_balance_error"] < 0.01 or any(w.startswith("energy balance error")
                                                        for w in impact["warnings"])
    careful = mpfem.run(S.impact_scene(S.IMPACT_DT_SAFETY)).summary
    assert careful["energy_balance_error"] < 0.01
    fast = S.overlap_scene(option="warn")
    fast["solver"]["duration"] = 2.0e-6
    overlap = mpfem.run(fast).summary
    assert overlap["max_ke_ie_ratio"] > 0.05
    assert any(w.startswith("ALLKE/ALLIE") for w in overlap["warnings"])
    sim = Scene.from_dict(S.large_dt_scene()).simulation()
    sim.terms.append(_UnbookedPush())
    unbooked = sim.run().summary
    assert unbooked["energy_balance_error"] > 0.01
    assert any(w.startswith("energy balance error") for w in unbooked["warnings"])


def test_strict_run_turns_warnings_into_exit_status_4(tmp_path, capsys):
    path = tmp_path / "scaled.toml"
    path.write_text(_toml(S.isochoric_plastic_scene()))
    assert main(["run", str(path)]) == 0
    assert main(["run", str(path), "--strict"]) == 4
    assert "mass scaling adds" in capsys.readouterr().err


def test_verify_stability_json_rows(capsys):
    assert main(["verify", "stability", "--json", "--case", "forced_dt_3x", "--case", "sliver_elements"]) == 0
    rows = json.loads(capsys.readouterr().out)
    assert [r["case"] for r in rows] == ["forced_dt_3x", "sliver_elements"]
    for r in rows:
        assert {"case", "outcome", "message", "energy_balance_error", "steps", "wall_s"} <= set(r)
    assert rows[0]["outcome"] == "error" and "stable limit" in rows[0]["message"]
    assert rows[1]["outcome"] == "stable"


# -- what the summary says about the increment and the first steps ------------------------------
def test_summary_names_the_penalty_that_controls_the_increment():
    """Walls at 1000x the default penalty: the elements allow 100x the increment the walls' springs
    do, and the summary says the springs limit it, and by how much."""
    s = mpfem.run(S.wall_penalty_scene(S.STIFF_FACTOR, duration=1.0e-5)).summary
    assert s["increment_limited_by"].startswith("penalty springs")
    assert "top" in s["increment_limited_by"]
    assert s["penalty_increment"] == pytest.approx(s["dt"], rel=1e-9)
    assert 0.9 * s["controlling_element"]["dt_element"] > 50 * s["dt"]


def test_mass_scaling_that_misses_its_target_says_why():
    """On the sliver mesh the walls' springs keep the increment at 0.84 of the mass-scaling
    target: the summary warns and names the penalty springs."""
    s = S.run_case("sliver_mass_scaled").result.summary
    target = S.sliver_free_increment()
    assert s["dt"] < 0.9 * target
    assert any("targets dt" in w and "penalty springs" in w for w in s["warnings"])


def test_energy_check_does_not_fire_on_round_off_at_the_first_step():
    """With friction and history_every = 1 the energies at step 1 are round-off (1e-12 mJ); the
    blow-up check waits ENERGY_CHECK_MIN_STEPS steps, and the run is sound."""
    scene = S.wall_stick_slip_scene()
    scene["output"]["history_every"] = 1
    try:
        s = mpfem.run(copy.deepcopy(scene)).summary
    except InstabilityError as exc:
        pytest.fail(str(exc))
    assert s["energy_balance_error"] < 1e-3


def test_energy_check_needs_the_blow_up_to_persist(monkeypatch):
    """A blow-up is the balance error above half the energy scale at ENERGY_BLOWUP_CHECKS checks
    in a row (an unstable increment grows it by decades from one check to the next). A single
    crossing that falls back - a packing's first impact, when the energies jump from round-off
    to 1e-5 mJ within a few increments - is no blow-up; an error that stays up is. Driven through
    Simulation._check_energy with the energies given, so each branch is seen once."""
    from mpfem.solver.simulation import ENERGY_BLOWUP_CHECKS, ENERGY_CHECK_MIN_STEPS, Simulation, _History

    class _State:
        step, t = 10 * ENERGY_CHECK_MIN_STEPS, 0.0

    sim = Simulation.__new__(Simulation)
    sim.out_dir = None
    monkeypatch.setattr(sim, "_worst_node", lambda state: "node 0", raising=False)
    monkeypatch.setattr(sim, "_dt_cause", lambda: "a test", raising=False)
    hist = _History.__new__(_History)
    hist.energy_scale, hist.blowup_checks = 0.0, 0
    calm = {"ALLIE": 1.0, "ALLKE": 0.0, "ALLWK": 1.0, "ETOTAL": 1e-6}
    burst = {"ALLIE": 1.0, "ALLKE": 0.0, "ALLWK": 1.0, "ETOTAL": 0.9}
    sim._check_energy(_State, burst, 0.0, hist, [])  # one crossing: nothing raised
    sim._check_energy(_State, calm, 0.0, hist, [])  # it fell back: the count restarts
    assert hist.blowup_checks == 0
    for _ in range(ENERGY_BLOWUP_CHECKS - 1):
        sim._check_energy(_State, burst, 0.0, hist, [])
    with pytest.raises(InstabilityError, match="energy blow-up"):
        sim._check_energy(_State, burst, 0.0, hist, [])


def test_initial_overlap_is_refused_before_the_first_step():
    """A block sunk 0.05 mm into its base: an InputError that names the overlap and the options,
    before any step; 'shrink' refuses it too (clearing it would shrink the parts by 15 %,
    beyond scene.MAX_SHRINK = 1 %), naming the overlap and the remedies; a 0.002 mm overlap
    it clears (by 0.6 %) and says so."""
    from mpfem.errors import InputError

    with pytest.raises(InputError, match="overlap") as info:
        mpfem.run(S.overlap_scene())
    assert "shrink" in str(info.value)
    with pytest.raises(InputError, match=r"overlap by up to 0\.05 mm.*15\.\d%.*separate the particles") as info:
        mpfem.run(S.overlap_scene(option="shrink"))
    assert "'warn'" in str(info.value)
    s = mpfem.run(S.overlap_scene(S.SMALL_OVERLAP, option="shrink")).summary
    assert s["max_penetration"] == 0.0 and s["energy_balance_error"] < 0.01
    assert any("shrinking 2 overlapping part(s)" in w for w in s["warnings"])
