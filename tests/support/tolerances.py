"""Tolerances for values the package SHIPS (reference optima, datasets, Pareto fronts) recomputed here.

Those values were computed once, on the machine that built them. numpy picks CPU-specific SIMD code for
``exp``/``sin``/``cos`` and OpenBLAS picks CPU-specific LAPACK kernels, so another CPU (or numpy/BLAS build)
rounds differently, and the modal evaluators' eigen-decompositions amplify that. Measured on an AMD EPYC
machine against data built elsewhere: metrics up to 2.2e-11 relative (CF), ``J_mixed`` up to 7.2e-11 (a sum
of normalised terms near its minimum), constraints of designs on the rattle-space boundary up to +5.9e-15.
Values computed in the same process are compared at 1e-12 or tighter elsewhere in the suite.
"""

STORED_RTOL = 1e-9  # relative: a shipped value recomputed on this machine
STORED_G_ATOL = 1e-12  # absolute, on the normalised constraints g (feasible: g <= 0) of a shipped design
