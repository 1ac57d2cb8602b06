"""snpd: adaptive leader-follower formation control with a single-neuron PD trained by a regularized EKF."""

__version__ = "0.1.0"
