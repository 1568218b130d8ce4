"""CURI in MuJoCo: ``curi.CuriScene`` (MJCF shared with Pinocchio), ``ik.solve_ik``, and the 1 kHz
Cartesian impedance controller ``controller.track``."""
