"""System identification: stepped sines → frequency response → third-order fit → LPV model.

Modules
-------
design
    Stepped-sine experiment design (frequencies, settling, amplitude schedule).
estimator
    Sinusoidal-correlation and least-squares sine-fit frequency-response estimators.
fit
    Fit of the paper's third-order structure (eq. (13)) with the inertia fixed.
lpv_fit
    Polynomials in p̄ for η, T, d, k and the resulting :class:`softarm.model.lpv.LPVModel`.
csvdata
    Recorded-data CSV files (load, validate, split into segments, export).
pipeline
    ``identify``: segments → frequency points → fits → LPV model.
plots
    Pure plotting functions returning matplotlib figures.
"""
