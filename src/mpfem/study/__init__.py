"""Error against run time: verification cases against analytical references, parameter studies."""
