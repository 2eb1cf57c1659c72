"""Which dynamics is this? Encode a few fe/HalfCheetahHiP-v0 episodes and tell them apart.

The pretrained encoder turns each episode's 100 example transitions into 64 coefficients. Episodes with
similar hidden parameters get similar coefficients; and the right episode's coefficients predict that
episode's transitions better than any other episode's do.

    python examples/identify_dynamics.py
"""

import gymnasium as gym
import numpy as np

import fe_envs
from fe_envs.wrappers import FunctionEncodingWrapper

env = FunctionEncodingWrapper(gym.make("fe/HalfCheetahHiP-v0"))  # the shipped encoder for this id
encoder = env.encoder
names = env.unwrapped.hidden_param_names
tasks = {
    "stock": {},
    "stock, resampled examples": {},
    "slippery": {"friction": 0.5},
    "no back thigh": {"bthigh_gear": 0.0},
    "long torso": {"torso_length": 1.5},
}
codes = {}
for i, (name, params) in enumerate(tasks.items()):
    _, info = env.reset(seed=i, options={"hidden_params": params})
    codes[name] = info["coefficients"]

print("cosine similarity of the coefficients to the stock dynamics':")
stock = codes["stock"]
for name, c in codes.items():
    cosine = float(c @ stock / (np.linalg.norm(c) * np.linalg.norm(stock)))
    print(f"  {name:<28} {cosine:+.3f}")

# Prediction: the stock coefficients describe the stock dynamics, not the others.
base = env.unwrapped
rng = np.random.default_rng(0)
print("normalised MSE of predicting each dynamics with the stock coefficients vs its own:")
for name, params in tasks.items():
    base.reset(seed=0, options={"hidden_params": params})
    data = base.example_transitions(1000, rng)
    scale = encoder.y_scale.numpy()
    own = encoder.compute_coefficients(data["x"][:200], data["y"][:200])
    mse = {
        label: float(np.mean(((encoder.predict(data["x"][200:], c) - data["y"][200:]) / scale) ** 2))
        for label, c in (("stock", stock), ("own", own))
    }
    print(f"  {name:<28} stock {mse['stock']:.4f}   own {mse['own']:.4f}")
del fe_envs
