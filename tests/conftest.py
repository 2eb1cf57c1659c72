"""Shared test configuration: keep torch to one thread so two pytest workers do not fight for cores."""

import torch

torch.set_num_threads(1)


def make_stock_half_cheetah(**kwargs):
    """Gymnasium's own HalfCheetah-v5, made without writing MUJOCO_LOG.TXT into the working directory.

    Its stock model's deprecated settotalmass warns under MuJoCo 4, and MuJoCo's default warning
    handler appends the warning to that file; here the warning goes to Python and is ignored.
    """
    import warnings

    import gymnasium as gym

    from fe_envs.envs._cheetah_model import mujoco_warnings_to_python

    with mujoco_warnings_to_python(), warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return gym.make("HalfCheetah-v5", **kwargs)
