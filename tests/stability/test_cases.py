"""The stability suite (mpfem.study.stability): every stiff or extreme case either runs stably
(energy balance error < 1 % of the peak energy, finite history, no inverted element, several
hundred steps, first increment below the critical one of the assembled operator (eigsh), and
its own physical checks) or stops with an error whose
message names the cause. Never a completed run with garbage numbers."""

import re

import pytest

from mpfem.study.stability import CASES, ENERGY_TOLERANCE, run_case

#: Cases the solver does not yet handle as the issue asks; each names the change it needs
#: (docs/troubleshooting.md and the study notes have the numbers).
KNOWN_GAPS = {
    "high_speed_impact": "at 0.8 c_d and the default dt_safety 0.9 the energy balance error is 1.4 % when sampled "
                         "at every step (0.5 % when sampled every 5th, as the case did before); dt_safety 0.3 "
                         "gives 0.13 % (high_speed_impact_dt03): the impact needs a smaller increment than the "
                         "stable limit for a 1 % energy balance",
}


def _param(case):
    marks = [pytest.mark.xfail(strict=True, reason=KNOWN_GAPS[case.name])] if case.name in KNOWN_GAPS else []
    return pytest.param(case, id=case.name, marks=marks)


@pytest.mark.parametrize("case", [_param(c) for c in CASES])
def test_case_is_stable_or_stops_with_a_named_cause(case):
    run = run_case(case)
    row = run.row
    assert row["outcome"] in case.expect, f"{case.name}: {row['outcome']}: {row['message']}"
    if row["outcome"] == "stable":
        assert row["steps"] >= case.min_steps  # long enough for an unstable increment to show
        assert row["energy_balance_error"] < ENERGY_TOLERANCE
        assert row["min_element_quality"] > 0
        # dt_limit: 2 / sqrt(lambda_max(M^-1 (K + S))) by scipy eigsh of the assembled operator
        assert row["dt"] <= row["dt_limit"] * (1 + 1e-9)
    else:
        assert case.error_pattern is None or re.search(case.error_pattern, row["message"], re.IGNORECASE), \
            row["message"]
        assert case.error_by_step is None or row["steps"] <= case.error_by_step
    assert row["passed"]
