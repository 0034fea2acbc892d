"""The link to a valve board and a motion-capture stream (control side): the wire protocol and
the stack's configuration of the link. The simulated board is :mod:`softarm.sim.board`."""
