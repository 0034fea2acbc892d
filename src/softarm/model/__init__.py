"""The identified LPV model as data (paper Sec. IV, eq. (13))."""
