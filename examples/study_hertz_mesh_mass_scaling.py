"""Error against run time for Hertz (one MCC granule between two platens): mesh size x mass scaling.

Runs ``mpfem.study.run("hertz", ...)`` over contact mesh sizes and mass-scaling target
increments, prints the table, the Richardson estimate (reference: Hertz with the finite-sphere
term, so the Richardson value is a check on the analytical one), the Pareto front and the
cheapest setting within ``TOLERANCE``, and writes the log-log plot of error against wall time.

The same from the command line::

    mpfem study hertz --vary mesh_size=0.04,0.03,0.02,0.015 \\
        --vary mass_scaling.target_dt=1e-8,2e-8,5e-8 --tolerance 0.02 --plot hertz_study.png

Run: ``python examples/study_hertz_mesh_mass_scaling.py [OUT_DIR] [--quick]``.
"""

import sys
from pathlib import Path

import mpfem.study

#: Contact mesh sizes (mm) and mass-scaling target increments (s) of the grid.
MESH_SIZES = (0.04, 0.03, 0.02, 0.015)
TARGET_DTS = (1.0e-8, 2.0e-8, 5.0e-8)
#: The quick grid (the test of this example).
QUICK = {"mesh_size": [0.04, 0.03], "mass_scaling.target_dt": [5.0e-8]}
#: Requested accuracy of the platen force at a/R = 0.25.
TOLERANCE = 0.02


def main(out_dir=".", quick=False):
    vary = QUICK if quick else {"mesh_size": list(MESH_SIZES), "mass_scaling.target_dt": list(TARGET_DTS)}
    result = mpfem.study.run("hertz", vary=vary, reference="hertz", quantity="wall.top.force_z", threads=1)
    print(result.summary_text(TOLERANCE))
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    result.plot(out / "study_hertz.png", tolerance=TOLERANCE,
                title="Hertz platen test: force error at a/R = 0.25 against wall time")
    (out / "study_hertz.json").write_text(result.to_json())
    return result


if __name__ == "__main__":
    args = [a for a in sys.argv[1:] if not a.startswith("--")]
    main(args[0] if args else ".", quick="--quick" in sys.argv)
