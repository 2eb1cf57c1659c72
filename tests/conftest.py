"""Shared test configuration: keep torch to one thread so two pytest workers do not fight for cores."""

import torch

torch.set_num_threads(1)
