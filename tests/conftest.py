"""Test-wide settings: one torch thread per test process (pytest-xdist runs several)."""
import torch

torch.set_num_threads(1)
