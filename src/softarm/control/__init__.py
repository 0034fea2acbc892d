"""Angle control at 50 Hz: gain-scheduled feedback, gravity feedforward, closed loop, trajectories.

Modules
-------
feedback      gain-scheduled PID C_i(s, p̄, m) = κ_i (J s² + d_i s + k_i)/s with roll-off (Tustin)
feedforward   gravity feedforward on β and the static pressure of a pose
closed_loop   ideal and realised closed loop (reference → angle), stability over the (p̄, m) grid
trajectories  50 Hz references (α, β, p̄, load) with phases; built-ins and waypoint files
pressure_pid  the 1 kHz bellows pressure loops (below the backend boundary)

Submodules are imported explicitly (``from softarm.control.feedback import ...``); this package
module imports nothing so that each block stays independent.
"""
