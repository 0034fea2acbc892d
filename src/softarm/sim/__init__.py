"""The simulation side: the twin behind the backend boundary, as the stack sees any arm.

* :mod:`softarm.sim.backend`: :class:`SimBackend` (one twin and its simulated valve board) and
  :class:`SimBatch` (many arms at once);
* :mod:`softarm.sim.cell`: :class:`TwinCell`, the twin as a pipeline cell (ground truth for the
  logs, the twin's verdict as a trial's score), and the pick-and-place scene;
* :mod:`softarm.sim.fault_matrix`: the fault matrix's simulated cell.

Nothing control-side imports this package (``tests/test_architecture.py``); the physics itself
is :mod:`softarm.twin`.
"""
