"""Sec. 2-3 of the paper: the SNPD and its regularized EKF (eqs 5-12), formation kinematics (eqs 1-4),
saturation, formation shapes, and the baselines the SNPD is compared with.

Imports only :mod:`snpd.errors`, :mod:`snpd.checks` and :mod:`snpd.elementwise` (no vision, sim,
matplotlib or ROS)."""
