"""The link to a valve board and a motion-capture stream: wire protocol (control side), the
stack's configuration of the link, and (simulation side, :mod:`softarm.net.board`) the twin
served as a virtual board in real time."""
