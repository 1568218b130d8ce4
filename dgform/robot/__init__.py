"""CURI in MuJoCo: ``scene.CuriScene`` (MJCF shared with Pinocchio), ``ik.solve_ik``, and the 1 kHz
Cartesian impedance controller ``controller.track``."""
