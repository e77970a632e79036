"""The explicit step loop (``mpfem.run(scene)``, in ``mpfem.scene``, builds one and runs it).

One step (central difference with half-step velocities; JAX-MD's velocity-Verlet shape)::

    forces      f(t) = f_terms(x(t)) - f_int(x(t), v(t - dt/2))      InternalForce + terms
    increment   dt_new = safety * min(min_e dt_e(x(t)), dt_terms)       (or a forced dt)
    kick        v(t + dt_new/2) = v(t - dt/2) + (dt + dt_new)/2 * f / m
    drift       x(t + dt_new) = x(t) + dt_new * v(t + dt_new/2)

History at t uses the on-step velocity v(t) = v(t - dt/2) + dt_new/2 * f / m.
Energies (mJ): ALLKE kinetic, ALLIE internal (elastic + plastic), ALLPD plastic dissipation,
ALLVD bulk-viscosity dissipation (and any term's damping), ALLWK work of the walls (and of decaying initial-overlap offsets) on the body, ALLCE stored penalty
energy, ALLFD friction dissipation, ETOTAL = ALLKE + ALLIE + ALLVD + ALLFD + ALLCE - ALLWK
(constant in an exact integration, equal to the initial kinetic energy).
"""

from __future__ import annotations

import math
import time as _time
from dataclasses import dataclass, field, fields, replace
from pathlib import Path

import numpy as np

from mpfem.errors import InputError, InstabilityError
from mpfem.material.base import J2
from mpfem.solver import _kernels as solver_kernels
from mpfem.solver import guard
from mpfem.solver.guard import TIME_TOLERANCE
from mpfem.solver.model import Model, State, new_state
from mpfem.solver.terms import InternalForce
from mpfem.solver.threads import choose_threading_layer, threading_layer

ENERGY_KEYS = ("ALLKE", "ALLIE", "ALLPD", "ALLVD", "ALLWK", "ALLCE", "ALLFD", "ETOTAL")

#: An energy balance error above this fraction of the energy scale is an instability, not an
#: inaccuracy: no stable explicit run gets anywhere near it.
ENERGY_BLOWUP_FRACTION = 0.5
#: A blow-up is the error above ENERGY_BLOWUP_FRACTION at this many checks in a row: an unstable
#: increment grows the error by orders of magnitude from one check to the next, while the first
#: impact of a packing (energies ~1e-8 mJ that jump by three decades within a few increments, the
#: scale catching up with the work only a check later) can cross it once and fall back (measured:
#: 50 periodic granules, SR 2/3: 1.9e-8 mJ against a scale of 3.3e-8 mJ at step 725, then 3e-5
#: of the scale 25 steps on).
ENERGY_BLOWUP_CHECKS = 2
#: Energy balance is checked at least this often (steps) for blow-up...
ENERGY_CHECK_EVERY = 25
#: ... from this step on: before, the energies are round-off sized and their ratio means nothing
#: (an unstable increment still blows up within a few dozen steps, far above the threshold).
ENERGY_CHECK_MIN_STEPS = 20
#: What to do with particles that overlap before the first step.
INITIAL_OVERLAP = ("error", "warn")
#: The increment may fall this far below a mass-scaling target before the summary warns.
TARGET_DT_SLACK = 0.95
#: Summary warnings (the thresholds users of Abaqus/Explicit know).
KE_IE_WARNING = 0.05
ENERGY_ERROR_WARNING = 0.01
ADDED_MASS_WARNING = 0.10
#: Models with fewer elements than this run on one thread unless ``threads`` is given (from
#: this size up: all of numba's threads, NUMBA_NUM_THREADS): a parallel kernel launch costs
#: 5-200 us (more on a busy machine), more than the whole element pass of a small model. Set
#: just below the smallest model measured faster on 2 threads of an idle 2-core machine: the
#: whole step (bench_gmsh.py, gmsh cube renumbered, J2 tet4-anp, two walls) 1.43x at 2 537
#: tets, 1.39x at 6 392; the default compaction job (18 771 tets, contact) 1.56x; the same bits
#: on any count. Below 2 537 tets the idle crossover was not measured: on a shared machine
#: (load 4-7 on 2 cores, ``benchmarks/bench_hot.py --crossover``) 2 threads were slower at
#: every size from 382 to 2 871 tets (0.02-0.4x), so on a busy machine give ``threads = 1``.
SERIAL_BELOW_ELEMENTS = 2_500
#: Energies below this fraction of the largest energy are treated as zero in ratios.
ENERGY_FLOOR = 1e-12


def energy_scale(energy: dict) -> float:
    """The run's energy scale (mJ): the largest of ALLIE, ALLKE, |ALLWK| over the history and
    |ETOTAL| at its start; the energy balance error and the quasi-static rows are relative to it."""
    return max(float(np.max(energy["ALLIE"])), float(np.max(energy["ALLKE"])),
               float(np.max(np.abs(energy["ALLWK"]))), abs(float(energy["ETOTAL"][0])))


def quasi_static_rows(history: dict) -> np.ndarray:
    """The history rows (bool mask) over which a run's ALLKE/ALLIE-type ratios are taken
    (summary ``max_ke_ie_ratio``): the second half of the run in time, with ALLIE above
    ENERGY_FLOOR of the energy scale."""
    E, t = history["energy"], history["time"]
    floor = ENERGY_FLOOR * max(energy_scale(E), ENERGY_FLOOR)
    return (t >= 0.5 * t[-1]) & (E["ALLIE"] > floor)


@dataclass
class Result:
    """What a run returns: ``history`` (dict of arrays), ``summary`` (dict), the model and the
    final state, and the files written."""

    history: dict
    summary: dict
    model: Model = field(repr=False)
    state: State = field(repr=False)
    files: dict = field(default_factory=dict)


@dataclass
class _LoopState:
    """Everything the step loop carries from one step to the next (checkpointed with the terms)."""

    state: State
    hist: "_History"
    dt_terms: float
    warnings: list = field(default_factory=list)
    e0: float | None = None
    dt_min_seen: float = math.inf
    controlling: tuple = (-1, math.inf)
    wall_s: float = 0.0
    stopped_by: str | None = None
    fields_entries: list = field(default_factory=list)


class Simulation:
    """An explicit run of ``model`` with force ``terms`` (walls, contact) for ``duration`` s.

    ``progress(state, energies)`` is called at every history output; ``stop(state, energies)``
    too, and a true result ends the run there (e.g. a target stress is reached). With
    ``checkpoint_every`` steps and an ``out_dir``, the run's state is saved to
    ``out_dir/checkpoint.h5`` at that interval (``mpfem.io.checkpoint``: arrays, no pickle),
    with ``spec``, the JSON-able description of how to build the run again (a scene, a
    compaction spec). A run rebuilt from the same spec and given ``restore(path)`` continues it
    and ends with the same bits as an uninterrupted run (same thread count); ``mpfem.scene.resume``
    and ``CompactionTest.run(resume=True)`` do both.
    """

    def __init__(self, model: Model, terms=(), duration: float = 1e-4, dt_safety: float = 0.9,
                 dt: float | None = None, history_every: int = 20, fields_every: int = 0,
                 out_dir: str | Path | None = None, threads: int | None = None, progress=None,
                 max_steps: int | None = None, name: str = "run", stop=None, checkpoint_every: int = 0,
                 initial_overlap: str = "error", notes=(), spec=None, contact_mass_scaling: bool = False):
        if not duration > 0:
            raise InputError("solver.duration", f"must be a positive time (s), got {duration}")
        if not dt_safety > 0:
            raise InputError("solver.dt_safety", f"must be positive, got {dt_safety}", "the usual value is 0.9")
        if dt is not None and not dt > 0:
            raise InputError("solver.dt", f"a forced increment must be positive (s), got {dt}")
        if history_every < 1:
            raise InputError("output.history_every", "must be at least 1 step")
        if initial_overlap not in INITIAL_OVERLAP:
            raise InputError("solver.initial_overlap", f"unknown option {initial_overlap!r}",
                             f"use one of {INITIAL_OVERLAP} (or 'shrink' in a scene)")
        if checkpoint_every and out_dir is None:
            raise InputError("checkpoint_every", "checkpoints need an output folder", "give out_dir")
        self.model = model
        self.terms = list(terms)
        if contact_mass_scaling:  # mass added to the contact nodes (solver.contact_mass), on masses of its own
            from mpfem.solver.contact_mass import ContactMassScaling

            masses = replace(model.masses, mass=model.masses.mass.copy(), inv_mass=model.masses.inv_mass.copy())
            self.model = model = replace(model, masses=masses)
            self.terms.append(ContactMassScaling(self.terms, dt_safety))
        self.duration = float(duration)
        self.dt_safety = float(dt_safety)
        self.forced_dt = dt
        self.history_every = int(history_every)
        self.fields_every = int(fields_every)
        self.out_dir = Path(out_dir) if out_dir is not None else None
        self.threads = threads
        self.progress = progress
        self.stop = stop
        self.max_steps = max_steps
        self.name = name
        self.checkpoint_every = int(checkpoint_every)
        self.initial_overlap = initial_overlap
        #: remarks made while the run was set up (they open the summary's warnings)
        self.notes = list(notes)
        #: how to build this run again (JSON-able, arrays and meshes allowed), saved in checkpoints
        self.spec = spec
        #: objects that record the run without acting on it (``name``, ``checkpoint_state()``,
        #: ``restore_state(dict)``): their state travels in the checkpoint with the terms'
        self.observers: list = []
        self.internal = InternalForce()
        self._increment_cache: dict = {}  # penalty_increment's springs that do not change
        self._element_bound0: float | None = None  # the smallest reference element increment (s), for the summary
        self._loop: _LoopState | None = None
        self._last_checkpoint = -1

    # ------------------------------------------------------------------------------------------
    def run(self) -> Result:
        import numba

        choose_threading_layer()
        previous_threads = numba.get_num_threads()
        threads = self.threads or (1 if self.model.n_elements < SERIAL_BELOW_ELEMENTS else None)
        if threads:
            numba.set_num_threads(min(int(threads), numba.config.NUMBA_NUM_THREADS))
        try:
            if self._loop is None:
                self._start()
            return self._steps()
        finally:
            numba.set_num_threads(previous_threads)

    @property
    def checkpoint_path(self) -> Path | None:
        from mpfem.io.checkpoint import CHECKPOINT_FILE

        return self.out_dir / CHECKPOINT_FILE if self.out_dir is not None else None

    def _checkpoint(self) -> None:
        from mpfem.io.checkpoint import write_checkpoint

        write_checkpoint(self.checkpoint_path, self.checkpoint_state(), self.spec)

    def checkpoint_state(self) -> dict:
        """Everything the step loop carries, as arrays and numbers: the State, the loop state,
        the history so far and each term's ``checkpoint_state()``."""
        loop, hist = self._loop, self._loop.hist
        missing = [t.name for t in self.terms if not hasattr(t, "checkpoint_state")]
        if missing:
            raise InputError("checkpoint_every", f"term {missing[0]!r} has no checkpoint_state()",
                             "give the term checkpoint_state/restore_state, or run without checkpoints")
        return {
            "state": {f.name: getattr(loop.state, f.name) for f in fields(loop.state)},
            "loop": {"dt_terms": loop.dt_terms, "warnings": list(loop.warnings), "e0": loop.e0,
                     "dt_min_seen": loop.dt_min_seen, "controlling": list(loop.controlling),
                     "wall_s": loop.wall_s, "stopped_by": loop.stopped_by,
                     "fields_entries": [list(e) for e in loop.fields_entries],
                     "last_checkpoint": self._last_checkpoint, "dt_ratio": getattr(self, "_dt_ratio", 0.0),
                     "dt_first": getattr(self, "_dt_first", None)},
            "history": {"time": np.asarray(hist.time), "dt": np.asarray(hist.dt), "energy_scale": hist.energy_scale,
                        "blowup_checks": hist.blowup_checks,
                        "energy": {k: np.asarray(v) for k, v in hist.energy.items()},
                        "records": {name: {k: np.asarray(v) for k, v in rec.items()}
                                    for name, rec in hist.records.items()}},
            "terms": {t.name: t.checkpoint_state() for t in self.terms},
            "observers": {o.name: o.checkpoint_state() for o in self.observers},
        }

    def restore(self, path: str | Path) -> None:
        """Continue from the checkpoint at ``path`` (a file or a run's folder): this run must be
        built from the spec that wrote it, up to its thread count (``io.checkpoint.same_run``;
        ``InputError`` otherwise)."""
        from mpfem.io.checkpoint import read_checkpoint, same_run

        saved, _, text = read_checkpoint(path)
        if not same_run(text, self.spec):
            raise InputError("--resume", f"the checkpoint at {path} was written by another run",
                             "resume with the scene or compaction.json of the run that wrote it")
        self._start()
        loop, hist = self._loop, self._loop.hist
        for name, value in saved["state"].items():
            current = getattr(loop.state, name)
            if isinstance(current, np.ndarray):
                current[...] = value
            elif isinstance(current, list):
                for c, v in zip(current, value):
                    if c is not None:
                        c[...] = v
            else:
                setattr(loop.state, name, value)
        s = saved["loop"]
        loop.dt_terms, loop.warnings, loop.e0 = s["dt_terms"], list(s["warnings"]), s["e0"]
        loop.dt_min_seen, loop.controlling, loop.wall_s = s["dt_min_seen"], tuple(s["controlling"]), s["wall_s"]
        loop.stopped_by = s["stopped_by"]
        loop.fields_entries[:] = [tuple(e) for e in s["fields_entries"]]
        self._last_checkpoint, self._dt_ratio = s["last_checkpoint"], s["dt_ratio"]
        if s.get("dt_first") is not None:  # the run's first increment (solver.guard)
            self._dt_first = s["dt_first"]
        h = saved["history"]
        hist.time, hist.dt, hist.energy_scale = list(h["time"]), list(h["dt"]), h["energy_scale"]
        hist.blowup_checks = int(h.get("blowup_checks", 0))
        hist.energy = {k: list(v) for k, v in h["energy"].items()}
        hist.records = {name: {k: list(v) for k, v in rec.items()} for name, rec in h["records"].items()}
        for t in self.terms:
            t.restore_state(saved["terms"][t.name])
        for o in self.observers:  # a checkpoint written before observers were saved has none
            if o.name in saved.get("observers", {}):
                o.restore_state(saved["observers"][o.name])

    def _start(self) -> None:
        model, terms = self.model, self.terms
        t0 = _time.perf_counter()
        for term in terms:
            term.bind(model)
        overlap_warnings = self._check_initial_overlaps()
        dt_terms = penalty_increment(model, terms, self._increment_cache, self.dt_safety)
        state = new_state(model)
        self._loop = _LoopState(state=state, hist=_History(model, terms), dt_terms=dt_terms,
                                warnings=self.notes + overlap_warnings)
        self._forces(state)
        self._loop.wall_s = _time.perf_counter() - t0

    def _check_initial_overlaps(self) -> list[str]:
        """Particles that overlap in the reference configuration would start with a contact force
        k g, possibly huge: refuse (or warn about) them before the first step."""
        out = []
        for term in self.terms:
            report = term.initial_overlaps(self.model) if hasattr(term, "initial_overlaps") else None
            if not report or report.get("max_penetration", 0.0) <= 0.0:
                continue
            text = (f"{report['pairs']} surface nodes of {term.name!r} penetrate other parts by up to "
                    f"{report['max_penetration']:.3g} mm ({report.get('max_penetration_fraction', 0.0):.1%} of "
                    "the local facet size) before the first step")
            if self.initial_overlap == "error":
                raise InputError("initial overlap", text, "separate the particles, or set "
                                 "solver.initial_overlap = 'shrink' (shrink overlapping parts) or 'warn'")
            relieve = getattr(term, "relieve_initial_overlaps", None)
            if relieve is None:
                out.append(text + "; the penalty pushes them apart at the first steps")
                continue
            from mpfem.contact.penalty import INITIAL_OVERLAP_RELIEF_FRACTION

            relieve(INITIAL_OVERLAP_RELIEF_FRACTION * self.duration, report["max_penetration"])
            out.append(text + f"; their springs start at zero and ramp up, pushing them apart over the first "
                       f"{INITIAL_OVERLAP_RELIEF_FRACTION:.0%} of the run ({INITIAL_OVERLAP_RELIEF_FRACTION * self.duration:.3g} s)")
        return out

    def _steps(self) -> Result:
        model, terms, loop = self.model, self.terms, self._loop
        state, hist, warnings = loop.state, loop.hist, loop.warnings
        t_start = _time.perf_counter() - loop.wall_s
        fields = None
        if self.fields_every and self.out_dir is not None:
            from mpfem.io.fields import FieldWriter

            fields = FieldWriter(self.out_dir / "fields", model, entries=loop.fields_entries)
        try:
            while True:
                if self.checkpoint_every and state.step > 0 and state.step % self.checkpoint_every == 0 \
                        and self._last_checkpoint != state.step:
                    loop.wall_s = _time.perf_counter() - t_start
                    self._last_checkpoint = state.step
                    self._checkpoint()
                dt_el, e_min, bad = self.internal.stable_dt(state)
                if bad >= 0:
                    self._fail(state, bad, "inverted or non-finite element", hist, warnings)
                changed = [getattr(t, "springs_changed", bool)() for t in terms]
                if any(changed):
                    loop.dt_terms = penalty_increment(model, terms, self._increment_cache, self.dt_safety,
                                                      changed)  # contact springs changed
                dt_stable = min(dt_el, loop.dt_terms)
                runaway = guard.runaway(self, state, dt_stable, dt_el, e_min)
                if runaway is not None:
                    self._raise(state, *runaway, hist, warnings)
                if self.forced_dt is not None:
                    dt_new = self.forced_dt
                    if state.step == 0 and dt_new > dt_stable:
                        warnings.append(f"forced dt {dt_new:.3g} s exceeds the stable limit {dt_stable:.3g} s "
                                        f"({dt_new / dt_stable:.2f}x)")
                else:
                    dt_new = self.dt_safety * dt_stable
                    if model.masses.target_dt is not None:  # mass scaling asked for this increment: no more
                        dt_new = min(dt_new, model.masses.target_dt)
                self._dt_ratio = dt_new / dt_stable
                e_bound = float(state.elem_dt[e_min]) if e_min >= 0 else dt_el  # the element bound's figure
                if e_bound < loop.controlling[1]:
                    loop.controlling = (e_min, e_bound)
                remaining = self.duration - state.t
                finished = remaining <= TIME_TOLERANCE * self.duration or (
                    self.max_steps is not None and state.step >= self.max_steps)
                if not finished:
                    loop.dt_min_seen = min(loop.dt_min_seen, dt_new)  # the stable increment, before clipping
                dt_new = min(dt_new, remaining)
                if finished or state.step % self.history_every == 0:
                    energies = hist.energies(state)
                    loop.e0 = energies["ETOTAL"] if loop.e0 is None else loop.e0
                    self._check_energy(state, energies, loop.e0, hist, warnings)
                    hist.append(state, energies, dt_new)
                    if self.progress is not None:
                        self.progress(state, energies)
                    if not finished and self.stop is not None and self.stop(state, energies):
                        loop.stopped_by = "stop condition"
                        finished = True
                elif state.step % ENERGY_CHECK_EVERY == 0:
                    self._check_energy(state, hist.energies(state), loop.e0, hist, warnings)
                if fields is not None and (finished or state.step % self.fields_every == 0):
                    fields.write(state, self.internal.element_stresses(model, state))
                if finished:
                    break
                solver_kernels.kick_drift(state.force, model.masses.inv_mass, state.v, state.x,
                                          0.5 * (state.dt + dt_new), dt_new)
                state.dt = dt_new
                state.t += dt_new
                state.step += 1
                self._forces(state)
        finally:
            if fields is not None:
                fields.close()
        wall_s = _time.perf_counter() - t_start
        summary = self._summary(state, hist, warnings, wall_s, loop.dt_min_seen, loop.controlling, terms)
        if loop.stopped_by:
            summary["stopped_by"] = loop.stopped_by
        history = hist.as_dict()
        result = Result(history=history, summary=summary, model=model, state=state)
        if self.out_dir is not None:
            result.files = self._write(history, summary)
        return result

    # ------------------------------------------------------------------------------------------
    def _forces(self, state: State) -> None:
        self.internal.apply(self.model, state)
        for term in self.terms:
            term.apply(self.model, state)

    def _check_energy(self, state, energies, e0, hist, warnings):
        scale = max(energies["ALLIE"], energies["ALLKE"], abs(energies["ALLWK"]), abs(e0), hist.energy_scale)
        hist.energy_scale = scale
        err = abs(energies["ETOTAL"] - e0)
        finite = all(math.isfinite(v) for v in energies.values())
        above = scale > 0 and err > ENERGY_BLOWUP_FRACTION * scale and state.step >= ENERGY_CHECK_MIN_STEPS
        hist.blowup_checks = hist.blowup_checks + 1 if above else 0
        if not finite or hist.blowup_checks >= ENERGY_BLOWUP_CHECKS:
            where = self._worst_node(state)
            self._raise(state, "energy blow-up", where,
                        f"energy balance error {err:.3g} mJ against an energy scale of {scale:.3g} mJ; "
                        + self._dt_cause(), hist, warnings)

    def _dt_cause(self) -> str:
        ratio = getattr(self, "_dt_ratio", 0.0)
        if ratio > 1.0:
            return (f"the increment is {ratio:.2f}x the stable limit (dt_safety or a forced dt above 1): "
                    "use dt_safety <= 0.9 and no forced dt")
        return ("likely a penalty stiffness or a mesh too distorted for the increment: lower penalty_scale, "
                "refine or remesh, or reduce the loading rate")

    def _worst_node(self, state) -> str:
        speed = np.einsum("ij,ij->i", state.v, state.v)
        if not np.all(np.isfinite(speed)):
            a = int(np.flatnonzero(~np.isfinite(speed))[0])
        else:
            a = int(np.argmax(speed))
        part = self.model.parts[int(self.model.topology.node_part[a])]
        if self.model.numbering.node_user is not None:  # the user's numbering
            a = int(self.model.numbering.node_user[a])
        return f"node {a - part.node_start} of part {part.name!r} (global node {a})"

    def _fail(self, state, e, what, hist, warnings):
        part = self.model.parts[int(self.model.topology.elem_part[e])]
        e = self.model.user_element(e)  # the user's numbering
        where = f"element {e - part.elem_start} of part {part.name!r} (global element {e})"
        if getattr(self, "_dt_ratio", 0.0) > 1.0:
            cause = self._dt_cause()
        else:
            cause = ("the element turned inside out: the deformation is too large for this mesh at this "
                     "increment (mpfem does not remesh during a run); lower dt_safety (e.g. 0.5), load more "
                     "slowly, lower the friction, or mesh the part finer where it is squeezed")
        self._raise(state, what, where, cause, hist, warnings)

    def _raise(self, state, what, where, cause, hist, warnings):
        output = None
        if self.out_dir is not None:
            summary = {"steps": state.step, "status": "unstable", "warnings": warnings,
                       "error": f"{what} at step {state.step}, {where}: {cause}"}
            files = self._write(hist.as_dict(), summary)
            output = str(files.get("history"))
        raise InstabilityError(what, step=state.step, time=state.t, where=where, cause=cause, output=output)

    def _summary(self, state, hist, warnings, wall_s, dt_min, controlling, terms) -> dict:
        model = self.model
        h = hist.as_dict()
        E = h["energy"]
        scale = energy_scale(E)
        err = float(np.max(np.abs(E["ETOTAL"] - E["ETOTAL"][0])) / scale) if scale > 0 else 0.0
        ok = quasi_static_rows(h)
        ratio = float(np.max(E["ALLKE"][ok] / E["ALLIE"][ok])) if np.any(ok) else None
        e_ctrl = controlling[0]
        ctrl_part = model.parts[int(model.topology.elem_part[e_ctrl])] if e_ctrl >= 0 else None
        summary = {
            "status": "completed",
            "steps": int(state.step),
            "time": float(state.t),
            "dt": float(h["dt"][0]) if h["dt"].size else None,
            "dt_min": float(dt_min) if math.isfinite(dt_min) else None,
            "wall_s": float(wall_s),
            "elements": model.n_elements,
            "nodes": model.n_nodes,
            "parts": len(model.parts),
            "added_mass_fraction": float(model.added_mass_fraction),
            "added_mass_per_part": {p.name: (p.added_mass / (p.mass - p.added_mass)) for p in model.parts},
            "energy_balance_error": err,
            "max_ke_ie_ratio": ratio,
            "controlling_element": ({"element": model.user_element(e_ctrl) - ctrl_part.elem_start, "part": ctrl_part.name,
                                     "dt_element": float(controlling[1])} if ctrl_part else None),
            "min_element_quality": float(_min_quality(model, state)),
        }
        for term in terms:
            for key, value in term.summary().items():
                if key == "max_penetration":
                    summary["max_penetration"] = max(summary.get("max_penetration", 0.0), value)
                    if not hasattr(term, "overlap_volume"):  # a wall: the deepest node behind it
                        summary["wall_penetration_max"] = max(summary.get("wall_penetration_max", 0.0), value)
                else:
                    summary[key if getattr(term, "top_level_summary", False) else f"{term.name}.{key}"] = value
        summary.setdefault("max_penetration", 0.0)
        summary.setdefault("wall_penetration_max", 0.0)
        summary.update(self.internal.summary(state))
        if self._element_bound0 is None:  # the reference element bound (the masses never change it)
            self._element_bound0 = float(model.element_stable_increments().min())
        dt_el0 = float(self.dt_safety * self._element_bound0)
        dt_pen = float(self.dt_safety * self._loop.dt_terms)
        limited = dt_pen < dt_el0
        spring_terms = ", ".join(t.name for t in terms if hasattr(t, "penalty_springs"))
        summary["increment_limited_by"] = "penalty springs of " + spring_terms if limited else "elements"
        summary["penalty_increment"] = dt_pen if math.isfinite(dt_pen) else None
        target = model.masses.target_dt
        if target is not None and summary["dt"] is not None and summary["dt"] < TARGET_DT_SLACK * target:
            cause = (f"the penalty springs of {spring_terms} allow only {dt_pen:.3g} s: "
                     "lower their penalty_scale" if limited else "the elements deformed since the scaling, or the "
                     "mesh's critical increment (dt_estimator) is below the element bounds the scaling used")
            warnings.append(f"mass scaling targets dt = {target:.3g} s but the run used {summary['dt']:.3g} s; {cause}")
        if ratio is not None and ratio > KE_IE_WARNING:
            warnings.append(f"ALLKE/ALLIE reaches {ratio:.3f} (> {KE_IE_WARNING}): the run is not quasi-static")
        if err > ENERGY_ERROR_WARNING:
            warnings.append(f"energy balance error {err:.3%} (> {ENERGY_ERROR_WARNING:.0%})")
        if model.added_mass_fraction > ADDED_MASS_WARNING:
            warnings.append(f"mass scaling adds {model.added_mass_fraction:.1%} of the mass (> {ADDED_MASS_WARNING:.0%})")
        summary["threading_layer"] = threading_layer()
        summary["warnings"] = warnings
        return summary

    def _write(self, history, summary) -> dict:
        from mpfem.io.history import write_history

        self.out_dir.mkdir(parents=True, exist_ok=True)
        path = self.out_dir / f"{self.name}.h5"
        write_history(path, history, summary)
        return {"history": path}


def penalty_increment(model: Model, terms, cache: dict | None = None, dt_safety: float = 1.0,
                      changed: list | None = None) -> float:
    """Stable increment (s) that the terms' penalty springs allow, in their current state.

    Terms with ``penalty_springs(model) -> (nodes, k)`` have their springs (row sums: a wall's
    spring k on its node; particle contact the row sums of its pairs, 2 k on a slave node and
    2 w_i k on its facet's nodes) summed per node first, so a node that touches two walls (an
    edge of the cell) or a wall and a particle is bounded by
    omega^2 = (2 / dt_a)^2 + sum k / m_a; planes with parallel normals count once per node (the
    larger spring), since a node cannot touch both; terms without springs give their own
    ``stable_dt``. Moving walls add their ``increment_bound`` (travel per increment).

    ``cache`` (a dict the caller keeps between calls): the springs of terms that do not change
    (no ``springs_changed``) and the nodes' element increments are summed once and kept there,
    so that a refresh costs a pass over the changing terms' nodes only. With ``changed`` (per
    term, what its ``springs_changed()`` said before this call) the sums are also kept after each
    changing term, and a refresh starts from the sum before the first term that changed, as
    long as every term before it has ``springs_change_reported`` (its springs change only when
    it says so: the walls' reach sets); the same additions in the same order, so the same bits.

    Mass-based springs (terms with ``stiffness_margin``, k = s m / dt^2): a node that carries
    only such springs is bounded by dt omega_a <= 2 itself, without the solver's ``dt_safety``
    (its increment here is divided by ``dt_safety``, which the solver multiplies back): the
    increment stays a Gershgorin bound, and a node at the mass-scaling target (dt_safety
    omega_e dt = 2) keeps the target while its row sum k_row / m stays below
    (1 - dt_safety^2) (2 / dt)^2, 0.19 (2 / dt)^2 at dt_safety 0.9. A pair adds at most
    2 s ROW_SUM_HEADROOM / dt^2 = 0.0625 (2 / dt)^2 to its slave's row (s = 0.1) and a mass-based
    wall s / dt^2 = 0.025 (2 / dt)^2: three pairs at full weight fit.

    With contact-aware selective mass scaling (a term with ``replaces_penalty_increment``,
    ``solver.contact_mass``) that term gives the increment: its springs on the nodes in contact,
    with the masses it added to them.
    """
    selective = next((t for t in terms if getattr(t, "replaces_penalty_increment", False)), None)
    if selective is not None:  # contact-aware selective mass scaling (solver.contact_mass)
        return selective.penalty_increment(model)
    static = cache.get("static") if cache is not None else None
    if static is None:
        static = _static_springs(model, terms)
        if cache is not None:
            cache["static"] = static
    k_static, bounds, dt_node = static
    k_row = cache.setdefault("k_row", np.empty_like(k_static)) if cache is not None else np.empty_like(k_static)
    changing = [i for i, term in enumerate(terms) if hasattr(term, "springs_changed") and hasattr(term, "penalty_springs")]
    partial = cache.setdefault("partial", {}) if cache is not None and changed is not None else None
    start = 0  # position in ``changing`` of the first term whose springs are summed again
    if partial:
        while (start < len(changing) - 1 and not changed[changing[start]] and changing[start] in partial
               and getattr(terms[changing[start]], "springs_change_reported", False)):
            start += 1
    k_row[:] = partial[changing[start - 1]] if start > 0 else k_static
    for i in changing[start:]:
        nodes, k = terms[i].penalty_springs(model)
        solver_kernels.add_springs(k_row, np.ascontiguousarray(nodes, dtype=np.int64),
                                   np.ascontiguousarray(k, dtype=np.float64))
        if partial is not None and i != changing[-1]:
            partial.setdefault(i, np.empty_like(k_row))[:] = k_row
    geometric = _geometric_spring_nodes(model, terms, cache)
    # nodes whose springs are all mass-based (``stiffness_margin``, geometric False): bound dt omega
    # <= 2 itself, the solver's dt_safety margin spent on them (divided out in the kernel,
    # multiplied back by the solver)
    margin = geometric if geometric is not None else _NO_FLAGS
    return min(bounds + [float(solver_kernels.spring_increment(k_row, dt_node, model.masses.mass, margin,
                                                               float(dt_safety)))])


#: ``spring_increment``'s margin flags when every node keeps the dt_safety margin (no mass-based springs).
_NO_FLAGS = np.zeros(0, dtype=bool)


def _geometric_spring_nodes(model: Model, terms, cache: dict | None) -> np.ndarray | None:
    """(n,) bool: nodes carrying a spring of a term without ``stiffness_margin``; None when no
    term has mass-based springs (then every node keeps the dt_safety margin)."""
    if not any(getattr(t, "stiffness_margin", False) for t in terms):
        return None
    flags = cache.get("geometric") if cache is not None else None
    if flags is None:
        flags = np.zeros(model.n_nodes, dtype=bool)
        for term in terms:
            springs = getattr(term, "penalty_springs", None)
            if springs is not None and not getattr(term, "stiffness_margin", False):
                flags[springs(model)[0]] = True
        if cache is not None:
            cache["geometric"] = flags
    return flags


def _static_springs(model: Model, terms) -> tuple[np.ndarray, list, np.ndarray]:
    """(per-node sum of the springs that do not change, the other terms' bounds, the nodes'
    element increments): the part of ``penalty_increment`` that stays the same during a run."""
    k_row = np.zeros(model.n_nodes)
    planes: dict[tuple, np.ndarray] = {}
    bounds = [math.inf]
    for term in terms:
        springs = getattr(term, "penalty_springs", None)
        if springs is None:
            bounds.append(term.stable_dt(model))
            continue
        bound = getattr(term, "increment_bound", None)
        if bound is not None:
            bounds.append(bound(model))
        if hasattr(term, "springs_changed"):
            continue
        nodes, k = springs(model)
        normal = getattr(term, "normal", None)
        if normal is None:
            np.add.at(k_row, nodes, k)
            continue
        # a node touches at most one of two parallel planes (opposite walls of a cell, two
        # platens): take the larger spring per node within each family of parallel planes
        axis = tuple(np.round(normal * np.sign(normal[np.argmax(np.abs(normal))]), 9))
        family = planes.setdefault(axis, np.zeros(model.n_nodes))
        np.maximum.at(family, nodes, k)
    for family in planes.values():
        k_row += family
    return k_row, bounds, model.node_stable_increments()


def _min_quality(model: Model, state: State) -> float:
    """Smallest normalised quality 3 r_in / r_out... approximated by the radius-ratio-free
    measure 6 sqrt(2) V / L_rms^3 (1 for a regular tet, 0 for a flat one) at the final state.

    ``solver._kernels.quality_parts`` (element-parallel) gives 6 sqrt(2) V and L_rms with the
    bits of the numpy expression ``_min_quality_numpy`` (tests/solver/test_thread_invariance.py);
    the power and the minimum stay numpy's."""
    m = model.n_elements
    scaled_volume, l_rms = np.empty(m), np.empty(m)
    solver_kernels.quality_parts(model.geometry.tets, state.x, 6.0 * math.sqrt(2.0), scaled_volume, l_rms)
    return float(np.min(scaled_volume / l_rms**3))


def _min_quality_numpy(model: Model, state: State) -> float:
    """``_min_quality`` in numpy over gathered (m, 4, 3) corner positions (the reference of its
    kernel, and the path it replaced: serial, 7.7 ms against the kernel's 0.27 ms on one thread at
    the default job's 18 771 elements, ``benchmarks/bench_hot.py --ab``)."""
    p = state.x[model.geometry.tets]
    d = p[:, [1, 2, 3, 2, 3, 3]] - p[:, [0, 0, 0, 1, 1, 2]]
    l_rms = np.sqrt(np.mean(np.einsum("ijk,ijk->ij", d, d), axis=1))
    vol = np.einsum("ij,ij->i", p[:, 1] - p[:, 0], np.cross(p[:, 2] - p[:, 0], p[:, 3] - p[:, 0])) / 6.0
    return float(np.min(6.0 * math.sqrt(2.0) * vol / l_rms**3))


class _History:
    """Rows of the history, appended every ``history_every`` steps."""

    def __init__(self, model: Model, terms):
        self.model = model
        self.terms = terms
        self.time: list[float] = []
        self.dt: list[float] = []
        self.energy = {k: [] for k in ENERGY_KEYS}
        self.records: dict[str, dict[str, list]] = {t.name: {} for t in terms}
        self.energy_scale = 0.0
        #: consecutive energy checks with the error above ENERGY_BLOWUP_FRACTION of the scale
        self.blowup_checks = 0

    def energies(self, state: State) -> dict[str, float]:
        """Energies at t; the on-step velocity is v(t) = v(t - dt/2) + dt/2 f(t) / m."""
        model = self.model
        ke = solver_kernels.on_step_kinetic_energy(model.masses.mass, state.v, state.force, model.masses.inv_mass,
                                                   0.5 * state.dt)
        vd = float(state.w_visc.sum())
        ie = float(state.w_int.sum()) - vd
        pd = sum(float(sv[:, J2.dissipation_slot].sum()) for sv in state.statevars if sv is not None)
        wk = ce = fd = 0.0
        for t in self.terms:
            e = t.energies()
            wk += e.get("ALLWK", 0.0)
            ce += e.get("ALLCE", 0.0)
            fd += e.get("ALLFD", 0.0)
            vd += e.get("ALLVD", 0.0)  # a term's viscous dissipation (the moduli probe's damping)
        return {"ALLKE": ke, "ALLIE": ie, "ALLPD": pd, "ALLVD": vd, "ALLWK": wk, "ALLCE": ce, "ALLFD": fd,
                "ETOTAL": ke + ie + vd + fd + ce - wk}

    def append(self, state: State, energies: dict, dt_next: float) -> None:
        self.time.append(state.t)
        self.dt.append(dt_next if dt_next > 0 else state.dt)
        for k in ENERGY_KEYS:
            self.energy[k].append(energies[k])
        for t in self.terms:
            rec = self.records[t.name]
            for k, v in t.record().items():
                rec.setdefault(k, []).append(v)

    def as_dict(self) -> dict:
        out = {"time": np.asarray(self.time), "dt": np.asarray(self.dt),
               "energy": {k: np.asarray(v) for k, v in self.energy.items()}}
        walls, others = {}, {}
        for t in self.terms:
            rec = {k: np.asarray(v) for k, v in self.records[t.name].items()}
            (walls if getattr(t, "kind", "term") == "wall" else others)[t.name] = rec
        out["walls"] = walls
        if others:
            out["terms"] = others
        return out

