"""Shared test helpers.

No suite-wide settings here (no torch thread count, no start method): the suite runs what users run.
"""


def make_stock_half_cheetah(**kwargs):
    """Gymnasium's own HalfCheetah-v5, made without writing MUJOCO_LOG.TXT into the working directory.

    Its stock model's deprecated settotalmass warns under MuJoCo 4, and MuJoCo's default warning
    handler appends the warning to that file; here the warning goes to Python and is ignored.
    """
    import warnings

    import gymnasium as gym

    from fe_envs.envs.cheetah_model import mujoco_warnings_to_python

    with mujoco_warnings_to_python(), warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return gym.make("HalfCheetah-v5", **kwargs)
