"""Speed at scale (issue 15): closed die to relative density 0.85 on packings of 27, 216 and
1,000 particles, ``mpfem bench --scale`` and ``benchmarks/bench_scale.py``.

Packings: 27 particles is the embedded default packing (made by ``random_packing(n=27, seed=6)``,
the same generator as ``mpfem packing --n 27 --seed 6``); the others are made once by
``mpfem packing --n N --seed PACKING_SEED`` and cached (``benchmarks/results/packings/`` by
default), with the generation time kept beside them (``generation.json``).

Each size runs in a fresh process (``python -m mpfem.perf.scale PACKING THREADS MAX_STEPS [CMS [NARROW]]``), so
that the peak resident memory (``ru_maxrss``) is that run's alone. The run is the compaction job
as ``mpfem compact`` builds it (``CompactionTest``, the shipped defaults), with every term's
``apply`` and the element forces wrapped in a timer. Figures per run:

- ``wall_s``: the solver loop (summary ``wall_s``, set-up and model build excluded);
  ``total_s`` adds the model build; ``cpu_s`` the process CPU time of the loop between the first
  and the last history row (on one thread the figure a loaded machine does not inflate much);
- ``ns_per_element_step`` (wall) and ``cpu_ns_per_element_step``: the all-in cost, time over
  steps x tets; ``cpu_element_ns_per_element_step`` the element forces alone
  (``InternalForce.apply``) in the same run, and ``cpu_all_in_over_element`` (``all_in_over_element``
  on the wall clock) their ratio: the issue's target is at most 1.5;
- ``cpu_contact_share``, ``cpu_walls_share`` (and the wall-clock ``contact_share``,
  ``walls_share``): particle contact and the walls as fractions of the loop;
- ``contact_ns_per_surface_node_step``: the particle-contact CPU time per contact (surface)
  node and step, flat when contact scales linearly with the surface; ``pair_slots_final`` and
  ``candidates_final`` the broad phase's (slave node, other part) slots and candidate facets at
  the end; ``contact_cpu_ms_per_step`` and ``contact_ns_per_pair_slot_step`` the same time per
  step and per slot and step (slots at the end); ``contact_split_cpu_s`` the CPU s of contact's
  pieces (``CONTACT_PIECES``: builds, rebuild check, parts' motion, narrow phase with the force
  kernel, scatter, and the selective mass update, a term of its own; every call in the run, also
  the few outside the step: the initial-overlap probe's build, the history's part forces);
  ``narrow_phase`` and
  ``narrow_phase_visits`` (the share of slot-steps the narrow phase visited);
- ``bytes_per_element``: peak RSS over tets; ``peak_rss_bytes`` that peak (bytes) and
  ``build_peak_rss_bytes`` the peak when the model is built, before the first step;
- ``contact_mass_scaling``: whether the run added mass to the nodes in contact (``CMS`` = on, off
  or default: the compaction default), ``contact_added_mass_max`` the summary's figure;
- ``ke_ie``: the summary's ``max_ke_ie_ratio`` (largest ALLKE/ALLIE over the second half).

With ``MAX_STEPS`` > 0 the run stops after that many steps (a partial run): the per-step cost is
then taken over the steps after ``PARTIAL_SKIP_FRACTION`` of them (the first steps relieve the
initial overlaps and fill the caches) and the full run is *extrapolated*:
``steps_projected`` = loading time / dt of the partial run, ``cpu_s_projected`` (``wall_s_projected``)
= CPU (wall) time per step x steps_projected. The cost per step grows as the contacts multiply,
so the projection is a lower bound; every extrapolated row says so (``extrapolated: true``).

Targets (issue 15, printed, never asserted): the default job within ``TARGET_DEFAULT_JOB_S`` and
1,000 particles within ``TARGET_1000_S`` on 2 threads, all-in at most ``TARGET_ALL_IN_OVER_ELEMENT``
times the element kernel. One-thread rows are judged on CPU time, others on wall time.
"""

from __future__ import annotations

import json
import os
import resource
import subprocess
import sys
import time
from pathlib import Path

#: Particle counts of the benchmark (issue 15).
SIZES = (27, 216, 1000)
#: Seed of the generated packings (the issue's 216-particle packing: ``--seed 1``).
PACKING_SEED = 1
#: Final relative density of the closed die.
TO_DENSITY = 0.85
#: Targets on the 2-core machine (issue 15): the default job (s), 1,000 particles on 2 threads
#: (s), the all-in cost over the element kernel's.
TARGET_DEFAULT_JOB_S = 10.0
TARGET_1000_S = 15 * 60.0
TARGET_ALL_IN_OVER_ELEMENT = 1.5
#: A partial run's per-step cost is taken after this fraction of its steps.
PARTIAL_SKIP_FRACTION = 0.25
#: Particles of the embedded default packing (the default job).
DEFAULT_PARTICLES = 27
#: ``ru_maxrss`` is in kibibytes on Linux.
RSS_UNIT_BYTES = 1024
#: The child process's word for ``contact_mass_scaling`` (None: the compaction default).
_CMS_WORDS = {None: "default", True: "on", False: "off"}


def default_cache() -> Path:
    return Path(__file__).resolve().parents[3] / "benchmarks" / "results" / "packings"


def packing_path(n: int, cache: Path | None = None, progress=None) -> tuple[str | None, dict]:
    """(packing.json path or None for the embedded default, generation info) of n particles,
    generating and caching it with ``mpfem packing --n n --seed PACKING_SEED`` if needed."""
    if n == DEFAULT_PARTICLES:
        return None, {"source": "embedded default packing (random_packing n=27 seed=6)", "generation_s": 0.0}
    folder = Path(cache or default_cache()) / f"n{n}_seed{PACKING_SEED}"
    meta = folder / "generation.json"
    if (folder / "packing.json").is_file() and meta.is_file():
        return str(folder / "packing.json"), json.loads(meta.read_text())
    folder.mkdir(parents=True, exist_ok=True)
    cmd = [sys.executable, "-m", "mpfem", "packing", "--n", str(n), "--seed", str(PACKING_SEED), "--out", str(folder)]
    if progress:
        progress(f"[bench --scale] generating {n} particles: mpfem packing --n {n} --seed {PACKING_SEED}")
    t0 = time.perf_counter()
    c0 = resource.getrusage(resource.RUSAGE_CHILDREN)
    proc = subprocess.run(cmd, capture_output=True, text=True)
    if proc.returncode != 0:
        raise RuntimeError(f"mpfem packing --n {n} failed: {proc.stderr.strip()[-500:]}")
    c1 = resource.getrusage(resource.RUSAGE_CHILDREN)
    info = {"source": f"mpfem packing --n {n} --seed {PACKING_SEED}", "generation_s": time.perf_counter() - t0,
            "generation_cpu_s": (c1.ru_utime + c1.ru_stime) - (c0.ru_utime + c0.ru_stime),
            "loadavg": list(os.getloadavg())}
    meta.write_text(json.dumps(info, indent=1))
    return str(folder / "packing.json"), info


def _timed(obj, name: str, timers: dict, key: str) -> None:
    """Wrap obj.name (a bound method) with timers that add the wall-clock time into timers[key]
    and the process CPU time into timers["cpu_" + key]."""
    fn = getattr(obj, name)

    def wrapper(*a, **k):
        t0 = time.perf_counter()
        c0 = time.process_time()
        out = fn(*a, **k)
        timers[key] = timers.get(key, 0.0) + time.perf_counter() - t0
        timers["cpu_" + key] = timers.get("cpu_" + key, 0.0) + time.process_time() - c0
        return out

    setattr(obj, name, wrapper)


#: The pieces of particle contact timed in a run (``contact_split``): (module or class, function,
#: key). The broad phase's builds, the rebuild check, the parts' motion (narrow_phase "active"),
#: the narrow phase with the force kernel, the scatter; and the selective mass update, a term of
#: its own. Wrapped in the run's child process only.
CONTACT_PIECES = (("mpfem.contact.search", "BroadPhase", "build", "contact_build"),
                  ("mpfem.contact.search", None, "max_displacement2", "contact_check"),
                  ("mpfem.contact._kernels", None, "part_motion", "contact_motion"),
                  ("mpfem.contact._kernels", None, "pair_forces", "contact_narrow"),
                  ("mpfem.contact._kernels", None, "scatter", "contact_scatter"),
                  ("mpfem.solver.contact_mass", "ContactMassScaling", "apply", "contact_mass"))


def _time_contact_pieces(timers: dict) -> None:
    import importlib

    for module, owner, name, key in CONTACT_PIECES:
        obj = importlib.import_module(module)
        _timed(getattr(obj, owner) if owner else obj, name, timers, key)


def scale_run(packing: str | None, threads: int = 1, max_steps: int = 0, to_density: float = TO_DENSITY,
              contact_mass_scaling: bool | None = None, narrow_phase: str | None = None) -> dict:
    """One closed-die run of ``packing`` (None: the default) in this process; see the module docstring.
    ``contact_mass_scaling``, ``narrow_phase``: the compaction options of those names (None: the
    compaction default)."""
    import numba

    from mpfem.compaction import CompactionSpec, CompactionTest

    t_import = time.perf_counter()
    threads = min(threads, numba.config.NUMBA_NUM_THREADS)  # the threads the run gets (NUMBA_NUM_THREADS caps them)
    numba.set_num_threads(threads)
    options = {} if contact_mass_scaling is None else {"contact_mass_scaling": bool(contact_mass_scaling)}
    if narrow_phase is not None:
        options["narrow_phase"] = narrow_phase
    test = CompactionTest(CompactionSpec(packing=packing, to_density=to_density, threads=threads, **options))
    timers: dict[str, float] = {}
    stamps: list[tuple[int, float, float]] = []
    build = test.simulation
    holder = {}

    def simulation():
        sim = build()
        holder["build_rss"] = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * RSS_UNIT_BYTES
        if max_steps > 0:
            sim.max_steps = max_steps
        _timed(sim.internal, "apply", timers, "elements")
        _time_contact_pieces(timers)
        for term in sim.terms:
            kind = "contact" if term.name == "contact" else ("walls" if getattr(term, "kind", "") == "wall" else "other")
            _timed(term, "apply", timers, kind)
        holder["sim"] = sim
        return sim

    test.simulation = simulation
    test.progress = lambda t, state, energies: stamps.append((state.step, time.perf_counter(), time.process_time()))
    result = test.run()
    total_s = time.perf_counter() - t_import
    s = result.summary
    sim = holder["sim"]
    contact = next((t for t in sim.terms if t.name == "contact"), None)
    steps, tets = int(s["steps"]), int(s["elements"])
    wall = float(s["wall_s"])
    # the loop between the first and the last history row, CPU time (one thread: the figure that
    # does not grow with the neighbours' load on a shared machine)
    cpu = stamps[-1][2] - stamps[0][2] if len(stamps) > 1 else None
    loop_steps = stamps[-1][0] - stamps[0][0] if len(stamps) > 1 else steps
    out = {"particles": int(s.get("parts", len(sim.model.parts))), "tets": tets, "nodes": int(s["nodes"]),
           "surface_nodes": int(contact.slaves.size) if contact is not None else 0,
           "steps": steps, "dt": s["dt"], "target_dt": sim.model.masses.target_dt,
           "increment_limited_by": s.get("increment_limited_by"), "threads": threads,
           "wall_s": wall, "total_s": total_s, "cpu_s": cpu,
           "ns_per_element_step": 1e9 * wall / max(steps * tets, 1),
           "cpu_ns_per_element_step": 1e9 * cpu / max(loop_steps * tets, 1) if cpu is not None else None}
    for key in ("elements", "contact", "walls", "other"):
        out[f"{key}_s"] = timers.get(key, 0.0)
        out[f"cpu_{key}_s"] = timers.get("cpu_" + key, 0.0)
    out["contact_split_cpu_s"] = {key: timers.get("cpu_" + key, 0.0) for *_, key in CONTACT_PIECES}
    out["element_ns_per_element_step"] = 1e9 * out["elements_s"] / max(steps * tets, 1)
    out["cpu_element_ns_per_element_step"] = 1e9 * out["cpu_elements_s"] / max(steps * tets, 1)
    out["all_in_over_element"] = wall / out["elements_s"] if out["elements_s"] > 0 else None
    # CPU shares over the whole run's terms (the timers cover every step, the loop stamps the rows)
    cpu_run = (cpu * steps / loop_steps) if cpu and loop_steps else None
    out["cpu_all_in_over_element"] = cpu_run / out["cpu_elements_s"] if cpu_run and out["cpu_elements_s"] else None
    for key in ("contact", "walls"):
        out[f"{key}_share"] = out[f"{key}_s"] / wall if wall > 0 else None
        out[f"cpu_{key}_share"] = out[f"cpu_{key}_s"] / cpu_run if cpu_run else None
    out["contact_ns_per_surface_node_step"] = (1e9 * out["cpu_contact_s"] / (steps * out["surface_nodes"])
                                               if out["surface_nodes"] and steps else None)
    out["broad_phase_builds"] = s.get("contact.broad_phase_builds")
    out["pair_slots_final"] = contact.search.n_slots if contact is not None else 0
    out["contact_cpu_ms_per_step"] = 1e3 * out["cpu_contact_s"] / steps if steps else None
    out["contact_ns_per_pair_slot_step"] = (1e9 * out["cpu_contact_s"] / (steps * out["pair_slots_final"])
                                            if out["pair_slots_final"] and steps else None)
    out["narrow_phase"] = test.spec.narrow_phase
    out["narrow_phase_visits"] = s.get("contact.narrow_phase_visits")
    out["candidates_final"] = contact.search.n_candidates if contact is not None else 0
    out["peak_rss_bytes"] = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * RSS_UNIT_BYTES
    out["build_peak_rss_bytes"] = holder.get("build_rss")
    out["bytes_per_element"] = out["peak_rss_bytes"] / tets
    out["contact_mass_scaling"] = bool(test.spec.contact_mass_scaling)
    out["contact_added_mass_max"] = s.get("contact_added_mass_max")
    out["ke_ie"] = s.get("max_ke_ie_ratio")
    out["axial_stress_final"] = s.get("axial_stress_final")
    out["relative_density_final"] = s.get("relative_density_final")
    out["extrapolated"] = max_steps > 0
    if max_steps > 0:
        skip = PARTIAL_SKIP_FRACTION * steps
        late = [row for row in stamps if row[0] >= skip]
        if len(late) >= 2 and late[-1][0] > late[0][0]:
            n = late[-1][0] - late[0][0]
            per_step, cpu_step = (late[-1][1] - late[0][1]) / n, (late[-1][2] - late[0][2]) / n
        else:
            per_step, cpu_step = wall / max(steps, 1), (cpu or 0.0) / max(loop_steps, 1)
        duration = float(test.duration)
        out["step_s"] = per_step
        out["cpu_step_s"] = cpu_step
        out["loading_time_s"] = duration
        out["steps_projected"] = duration / float(s["dt"])
        out["wall_s_projected"] = per_step * out["steps_projected"]
        out["cpu_s_projected"] = cpu_step * out["steps_projected"]
        out["ke_ie"] = None  # a partial run has no second half of the loading
    out["loadavg"] = list(os.getloadavg())
    return out


def run_child(packing: str | None, threads: int, max_steps: int, timeout: float | None = None,
              contact_mass_scaling: bool | None = None, narrow_phase: str | None = None) -> dict:
    """``scale_run`` in a fresh process (its own peak RSS); raises RuntimeError if it fails."""
    cmd = [sys.executable, "-m", "mpfem.perf.scale", packing or "default", str(threads), str(max_steps),
           _CMS_WORDS[contact_mass_scaling], narrow_phase or "default"]
    proc = subprocess.run(cmd, capture_output=True, text=True, timeout=timeout)
    if proc.returncode != 0:
        raise RuntimeError(f"scale run {packing or 'default'} failed: {proc.stderr.strip()[-800:]}")
    return json.loads(proc.stdout.strip().splitlines()[-1])


def target_lines(rows: list[dict]) -> list[str]:
    """The issue's targets, met or missed and by how much, for the rows measured. One-thread
    rows are judged on CPU time (the loop's, what an idle machine would take), others on wall time."""
    lines = []
    for r in rows:
        n, t = r["particles"], r["threads"]
        clock = "CPU" if t == 1 else "wall"
        if r.get("extrapolated"):
            run = r.get("cpu_s_projected") if t == 1 else r.get("wall_s_projected")
            tag = ", EXTRAPOLATED from a partial run"
        else:
            run = r.get("cpu_s") if t == 1 else r["wall_s"]
            tag = ""
        if n == DEFAULT_PARTICLES:
            lines.append(_line(f"default job ({n} particles, {t} thread(s), {clock} s of the loop{tag})", run,
                               TARGET_DEFAULT_JOB_S))
        if n == 1000:
            lines.append(_line(f"1,000 particles ({t} thread(s), the target is on 2; {clock} s of the loop{tag})", run,
                               TARGET_1000_S))
        ratio = r.get("cpu_all_in_over_element") if t == 1 else r.get("all_in_over_element")
        lines.append(_line(f"all-in / element kernel ({clock}), {n} particles, {t} thread(s)", ratio,
                           TARGET_ALL_IN_OVER_ELEMENT))
    return lines


def _line(name, value, target):
    if value is None:
        return f"  target {name}: not measured"
    state = "met" if value <= target else f"MISSED by {value / target:.2f}x ({value - target:.3g} over)"
    return f"  target {name}: {value:.4g} vs {target:.4g} -> {state}"


def linear_fit(rows: list[dict]) -> dict | None:
    """Contact CPU time per step against surface nodes and against pair slots (at the end of
    each run): the log-log slopes (1 = linear)."""
    pts = [r for r in rows if r.get("surface_nodes") and r["steps"] and r.get("pair_slots_final")]
    if len({r["surface_nodes"] for r in pts}) < 2:
        return None
    import numpy as np

    y = np.log([r["cpu_contact_s"] / r["steps"] for r in pts])
    nodes, slots = [r["surface_nodes"] for r in pts], [r["pair_slots_final"] for r in pts]
    return {"log_log_slope_contact_time_vs_surface_nodes": float(np.polyfit(np.log(nodes), y, 1)[0]),
            "log_log_slope_contact_time_vs_pair_slots": float(np.polyfit(np.log(slots), y, 1)[0]),
            "surface_nodes": nodes, "pair_slots_final": slots,
            "contact_cpu_s_per_step": [float(v) for v in np.exp(y)]}


def run_scale(sizes=SIZES, threads: int = 1, partial: dict | None = None, cache=None, progress=print,
              contact_mass_scaling: bool | None = None, narrow_phase: str | None = None) -> dict:
    """Every size of ``sizes`` (particles), each in its own process; ``partial`` {n: max_steps}
    runs those sizes partially (module docstring); ``contact_mass_scaling`` as ``scale_run``.
    Returns {"rows", "targets", "contact_scaling"}."""
    partial = partial or {}
    rows = []
    for n in sizes:
        path, gen = packing_path(n, cache, progress)
        if progress:
            progress(f"[bench --scale] {n} particles, {threads} thread(s)"
                     + (f", {partial[n]} steps (partial)" if partial.get(n) else "")
                     + f" ... (load {os.getloadavg()[0]:.2f})")
        row = run_child(path, threads, int(partial.get(n, 0)), contact_mass_scaling=contact_mass_scaling,
                        narrow_phase=narrow_phase)
        row["packing"] = gen.get("source")
        row["generation_s"] = gen.get("generation_s")
        rows.append(row)
    return {"rows": rows, "targets": target_lines(rows), "contact_scaling": linear_fit(rows),
            "loadavg_end": list(os.getloadavg()), "cpus": os.cpu_count()}


#: Columns of the printed table: (header, key, format).
COLUMNS = (("particles", "particles", "d"), ("tets", "tets", "d"), ("steps", "steps", "d"), ("dt s", "dt", ".3g"),
           ("wall s", "wall_s", ".1f"), ("CPU s", "cpu_s", ".1f"), ("CPU ns/el-step", "cpu_ns_per_element_step", ".0f"),
           ("elem CPU ns", "cpu_element_ns_per_element_step", ".0f"), ("all-in/elem", "cpu_all_in_over_element", ".2f"),
           ("contact", "cpu_contact_share", ".1%"), ("walls", "cpu_walls_share", ".1%"),
           ("contact CPU ms/step", "contact_cpu_ms_per_step", ".2f"), ("surface nodes", "surface_nodes", "d"),
           ("pair slots", "pair_slots_final", "d"), ("contact ns/node-step", "contact_ns_per_surface_node_step", ".1f"),
           ("contact ns/slot-step", "contact_ns_per_pair_slot_step", ".1f"),
           ("B/elem", "bytes_per_element", ".0f"), ("ALLKE/ALLIE", "ke_ie", ".2%"))


def format_table(out: dict) -> str:
    head = " | ".join(h for h, _, _ in COLUMNS)
    lines = [head]
    for r in out["rows"]:
        cells = []
        for _, key, fmt in COLUMNS:
            v = r.get(key)
            cells.append("-" if v is None else format(v, fmt))
        lines.append(" | ".join(cells))
        if r.get("extrapolated"):
            lines.append(f"  ({r['particles']} particles: partial run of {r['steps']} steps; EXTRAPOLATED full run "
                         f"{r['steps_projected']:.0f} steps x {r['cpu_step_s'] * 1e3:.1f} ms CPU = "
                         f"{r['cpu_s_projected']:.0f} CPU s; wall {r['wall_s_projected']:.0f} s at this load)")
    for r in out["rows"]:
        split = r.get("contact_split_cpu_s") or {}
        if split:
            lines.append(f"  ({r['particles']} particles: contact CPU s " + ", ".join(
                f"{k.removeprefix('contact_')} {v:.3g}" for k, v in split.items())
                + f"; narrow phase {r.get('narrow_phase')}, slot visits {r.get('narrow_phase_visits') or 0:.1%})")
    lines.extend(out["targets"])
    cs = out.get("contact_scaling")
    if cs:
        lines.append(f"  contact CPU time per step: log-log slope {cs['log_log_slope_contact_time_vs_surface_nodes']:.3f} "
                     f"against the surface nodes, {cs['log_log_slope_contact_time_vs_pair_slots']:.3f} against the "
                     "pair slots (1 = linear)")
    return "\n".join(lines)


def parse_sizes(text: str) -> tuple[int, ...]:
    from mpfem.errors import InputError

    try:
        sizes = tuple(int(s) for s in text.split(",") if s.strip())
    except ValueError:
        raise InputError("bench.sizes", f"expected particle counts like 27,216, got {text!r}") from None
    if not sizes or min(sizes) < 1:
        raise InputError("bench.sizes", f"expected positive particle counts like 27,216, got {text!r}")
    return sizes


def main(argv=None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    packing = None if argv[0] == "default" else argv[0]
    cms = {word: value for value, word in _CMS_WORDS.items()}[argv[3] if len(argv) > 3 else "default"]
    narrow = argv[4] if len(argv) > 4 and argv[4] != "default" else None
    print(json.dumps(scale_run(packing, int(argv[1]), int(argv[2]), contact_mass_scaling=cms, narrow_phase=narrow),
                     default=float))
    return 0


if __name__ == "__main__":
    sys.exit(main())
