"""Error against run time: verification cases against analytical references, parameter
studies (``run`` -> ``StudyResult``), and the stability suite (``mpfem.study.stability``)."""

from mpfem.study.grid import StudyResult, apply_knobs, run

__all__ = ["run", "StudyResult", "apply_knobs"]
