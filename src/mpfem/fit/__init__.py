"""Calibration and constitutive fitting (numpy/scipy only; works on anyone's data). See docs/fit.md.

Single particles (thesis ch. 3): :func:`fit_hertz`, :func:`analyse_breakage`, :func:`find_break`
and the Hertz formulas; frame compliance (§4.2.1): :func:`fit_compliance`.
Die tests and DPC (ch. 4, §2.3.2.3): :func:`analyse_die`, :func:`janssen_walker_mean`,
:func:`dpc_shear_line`, :func:`dpc_cap`.
Cocks–Sinka ellipse (ch. 7): :class:`CocksSinkaParameters`, :func:`load_cocks_sinka_data`,
:func:`fit_cocks_sinka`, :func:`fit_cocks_sinka_levels`, :func:`evaluate_cocks_sinka`.

Fitting functions return new objects and never modify their inputs.
"""

from mpfem.fit.calibrate import (BREAK_DROP_FRACTION, BreakageResult, ComplianceCurve, HertzFit,
                                 analyse_breakage, breakage_strength, effective_modulus, find_break,
                                 fit_compliance, fit_hertz, hertz_approach, hertz_contact_radius,
                                 hertz_force, hertz_peak_pressure)
from mpfem.fit.cocks_sinka import (THESIS_PARAMETERS, CocksSinkaData, CocksSinkaParameters, FitReport,
                                   LevelFit, SuspectRow, a1_from_closed_die, closed_die_ratio,
                                   closed_die_check, closed_die_relation, cocks_sinka_data, evaluate_cocks_sinka,
                                   fit_cocks_sinka, fit_cocks_sinka_levels, load_cocks_sinka_data,
                                   summarise_suspects)
from mpfem.fit.die import (analyse_die, diametrical_strength, dpc_cap, dpc_hardening, dpc_shear_line,
                           janssen_walker_mean, uniaxial_strength, volumetric_plastic_strain)

__all__ = [
    "BREAK_DROP_FRACTION", "BreakageResult", "ComplianceCurve", "HertzFit", "analyse_breakage",
    "breakage_strength", "effective_modulus", "find_break", "fit_compliance", "fit_hertz",
    "hertz_approach", "hertz_contact_radius", "hertz_force", "hertz_peak_pressure",
    "THESIS_PARAMETERS", "CocksSinkaData", "CocksSinkaParameters", "FitReport", "LevelFit", "SuspectRow",
    "a1_from_closed_die", "closed_die_check", "closed_die_ratio", "closed_die_relation", "cocks_sinka_data",
    "evaluate_cocks_sinka", "fit_cocks_sinka", "fit_cocks_sinka_levels", "load_cocks_sinka_data",
    "summarise_suspects",
    "analyse_die", "diametrical_strength", "dpc_cap", "dpc_hardening", "dpc_shear_line", "janssen_walker_mean",
    "uniaxial_strength", "volumetric_plastic_strain",
]
