"""Bimanual planning: the policy's handle waypoints -> a smooth 1 kHz dual-arm trajectory.

``bimanual.plan_bimanual`` (LQT with Bi-RP coupling), ``relative.fit_relative_model`` (the GMM over
the hands' relative motion), ``lqt`` (Riccati recursion and the batch oracle).
"""
