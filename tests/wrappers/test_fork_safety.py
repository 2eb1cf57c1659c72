"""Async vector envs of wrapped envs, run as users run them: default start method and torch threads.

The test suite itself must not decide this: the script runs in a fresh interpreter that inherits no
thread setting (OMP_NUM_THREADS and friends are removed from its environment).
"""

import os
import subprocess
import sys
import textwrap

SCRIPT = textwrap.dedent(
    """
    import gymnasium as gym
    import numpy as np
    import torch

    import fe_envs
    from fe_envs.wrappers import FunctionEncodingWrapper

    assert torch.get_num_threads() == {threads}, torch.get_num_threads()
    # A training script has used torch's thread pool before it builds its envs.
    torch.randn(512, 512) @ torch.randn(512, 512)
    envs = gym.make_vec(
        "fe/HalfCheetahHiP-v0",
        num_envs=8,
        vectorization_mode="async",
        wrappers=[lambda env: FunctionEncodingWrapper(env, source="{source}")],
    )
    obs, info = envs.reset(seed=0)
    for _ in range(30):
        obs, *_ = envs.step(envs.action_space.sample())
    envs.close()
    assert obs.shape == (8, envs.single_observation_space.shape[0]) and np.isfinite(obs).all()
    print("finished")
    """
)


def _run(source: str) -> subprocess.CompletedProcess:
    env = {k: v for k, v in os.environ.items() if not k.endswith("_NUM_THREADS")}
    threads = _default_threads(env)
    return subprocess.run(
        [sys.executable, "-c", SCRIPT.format(source=source, threads=threads)],
        env=env,
        capture_output=True,
        text=True,
        timeout=240,
    )


def _default_threads(env: dict[str, str]) -> int:
    probe = "import torch; print(torch.get_num_threads())"
    return int(subprocess.run([sys.executable, "-c", probe], env=env, capture_output=True, text=True).stdout)


def test_eight_async_workers_of_wrapped_envs_finish_with_default_threads() -> None:
    # Before the fix this hung forever in the workers' first torch call; the timeout turns a hang into
    # a failure.
    for source in ("examples", "online"):
        result = _run(source)
        assert result.returncode == 0 and "finished" in result.stdout, result.stderr[-3000:]
