"""Experiments built on the algorithms: the paper's Sec. 5.1 (fake_carla) and Sec. 5.2 (real_carla),
the lane-keeping study of cloning and RRI (lane), their statistics, reports and ``igrl reproduce``."""
