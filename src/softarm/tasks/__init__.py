"""Tasks above the 50 Hz loop: closed-loop tracking, closed-loop stepped sine, pick-and-place.

Modules
-------
tracking        trajectory (+ serial ILC correction) → gain-scheduled feedback + gravity
                feedforward → ξ → command; tracking errors and metrics
closed_loop_sine  closed-loop stepped sine (reference sinusoids → measured angle), compared with
                the nominal closed-loop model

Tasks never import the twin: they drive any :class:`~softarm.backends.base.Backend`.
"""
