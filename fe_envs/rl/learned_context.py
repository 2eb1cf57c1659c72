"""Learned contexts for agents: a transformer over the reset's example (x, y) pairs, trained by the RL loss.

The paper's ``PPO + Trans`` baseline (Ingebrand et al., ICML 2024, Section 5.2): the adversary data goes
into a transformer instead of the function encoder. Here the transformer reads the reset's
``info["function_data"]`` (the examples are not put into the observation: a set of 200 pairs would be
200 x 7 numbers per step, stored with every transition, while it changes only once an episode) and
returns one context vector per episode, which the agent concatenates to the observation. Its weights are
the agent's, so the policy's loss trains it end to end.

Shape letters as in ``fe_envs.encoder``: f example sets (episodes), e examples, n input dim, m output dim,
c context dim.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
import torch

TRANSFORMER_EXAMPLES = 200
"""Example points per reset for ``--context transformer`` unless ``--n-example-points`` says otherwise
(the paper's transformers were limited to 200 examples by memory)."""


@dataclass
class TransformerArgs:
    """The agents' ``--context transformer`` options (PPO's and DQN's ``Args`` inherit them)."""

    transformer_context_dim: int = 20
    """--context transformer: size of the context vector (20, as many as the tag encoder's coefficients)"""
    transformer_d_model: int = 64
    """--context transformer: width of the embeddings and of attention"""
    transformer_heads: int = 4
    """--context transformer: attention heads"""
    transformer_layers: int = 2
    """--context transformer: encoder layers"""


class ExampleSetTransformer(torch.nn.Module):
    """A context vector (f, c) from example sets ex_x (f, e, n), ex_y (f, e, m).

    Each pair (x, y) is embedded, a transformer encoder without positional encodings (the examples are a
    set) mixes them, and the mean over the examples goes through a linear layer. The same layers as
    ``fe_envs.encoder.baselines.ExampleTransformer``'s encoder side; that module predicts f(x) at query
    points instead of returning a vector, so it is not reused.

    Args:
        input_dim: n.
        output_dim: m.
        context_dim: c.
        d_model: width of the embeddings and of attention.
        n_heads: attention heads.
        n_layers: encoder layers.
        dim_feedforward: width of each layer's feed-forward block.

    Example:
        >>> _ = torch.manual_seed(0)
        >>> net = ExampleSetTransformer(2, 5, 8, d_model=16, n_heads=2, n_layers=1, dim_feedforward=32)
        >>> net(torch.randn(3, 10, 2), torch.randn(3, 10, 5)).shape
        torch.Size([3, 8])
    """

    def __init__(
        self,
        input_dim: int,
        output_dim: int,
        context_dim: int,
        *,
        d_model: int = 64,
        n_heads: int = 4,
        n_layers: int = 2,
        dim_feedforward: int = 128,
    ) -> None:
        super().__init__()
        self.input_dim, self.output_dim = input_dim, output_dim
        self.pair_embedding = torch.nn.Linear(input_dim + output_dim, d_model)
        layer = torch.nn.TransformerEncoderLayer(
            d_model, n_heads, dim_feedforward, dropout=0.0, batch_first=True, norm_first=True
        )
        self.encoder = torch.nn.TransformerEncoder(
            layer, n_layers, norm=torch.nn.LayerNorm(d_model), enable_nested_tensor=False
        )
        self.head = torch.nn.Linear(d_model, context_dim)

    @classmethod
    def from_args(cls, args: TransformerArgs, input_dim: int, output_dim: int) -> ExampleSetTransformer:
        """The transformer ``args`` describe, for example pairs of dims ``input_dim`` -> ``output_dim``
        (a family's n and m); its feed-forward blocks are twice ``d_model`` wide."""
        return cls(
            input_dim, output_dim, args.transformer_context_dim, d_model=args.transformer_d_model,
            n_heads=args.transformer_heads, n_layers=args.transformer_layers,
            dim_feedforward=2 * args.transformer_d_model,
        )  # fmt: skip

    def forward(self, ex_x: torch.Tensor, ex_y: torch.Tensor) -> torch.Tensor:
        """The context (f, c) of each example set."""
        expected = (self.input_dim, self.output_dim)
        if ex_x.ndim != 3 or ex_y.shape[:2] != ex_x.shape[:2] or (ex_x.shape[-1], ex_y.shape[-1]) != expected:
            raise ValueError(
                f"expected ex_x (f, e, {self.input_dim}) and ex_y (f, e, {self.output_dim}); received "
                f"{tuple(ex_x.shape)} and {tuple(ex_y.shape)}"
            )
        memory = self.encoder(self.pair_embedding(torch.cat([ex_x, ex_y], dim=-1)))
        return self.head(memory.mean(dim=1))


def examples_of(info: Mapping[str, Any]) -> tuple[np.ndarray, np.ndarray]:
    """``(x (e, n), y (e, m))`` of one env's reset info.

    Raises:
        ValueError: when the info has no ``function_data`` (the env was made with ``n_example_points=0``).
    """
    if "function_data" not in info:
        raise ValueError(
            f"expected a reset info with 'function_data' (an env made with n_example_points > 0); "
            f"received keys {sorted(info)}"
        )
    data = info["function_data"]
    return np.asarray(data["x"], np.float32), np.asarray(data["y"], np.float32)


def vector_reset_infos(infos: Mapping[str, Any], indices: Sequence[int]) -> list[dict[str, Any]]:
    """Single-env reset infos (only ``function_data``) of sub-envs ``indices`` of a vector env's infos: its
    reset's, or, under SAME_STEP autoreset, a step's for the sub-envs whose episode just ended."""
    data = infos["function_data"]
    return [{"function_data": {"x": data["x"][i], "y": data["y"][i]}} for i in indices]


class EpisodeContexts:
    """The example sets of the episodes of one rollout, and which episode each stored step belongs to.

    ``start(slot, info)`` begins a new episode in a vector env's slot; ``row[slot]`` is its episode. In the
    update, ``contexts(net, rows)`` runs the transformer once per distinct episode of a minibatch (with
    gradients) and hands each step its episode's context. ``keep_current()`` starts a new rollout with the
    episodes still running.

    Args:
        n_envs: slots of the vector env.
        device: where the example tensors live.
    """

    def __init__(self, n_envs: int, device: torch.device) -> None:
        self.device = device
        self.xs: list[torch.Tensor] = []
        self.ys: list[torch.Tensor] = []
        self.row = np.full(n_envs, -1, dtype=np.int64)

    def start(self, slot: int, info: Mapping[str, Any]) -> None:
        x, y = examples_of(info)
        self.xs.append(torch.as_tensor(x, device=self.device))
        self.ys.append(torch.as_tensor(y, device=self.device))
        self.row[slot] = len(self.xs) - 1

    def keep_current(self) -> None:
        self.xs = [self.xs[r] for r in self.row]
        self.ys = [self.ys[r] for r in self.row]
        self.row = np.arange(len(self.row))

    def contexts(self, net: ExampleSetTransformer, rows: torch.Tensor) -> torch.Tensor:
        """The context (B, c) of each step's episode ``rows`` (B,)."""
        unique, inverse = torch.unique(rows, return_inverse=True)
        ex_x = torch.stack([self.xs[r] for r in unique.tolist()])
        ex_y = torch.stack([self.ys[r] for r in unique.tolist()])
        return net(ex_x, ex_y)[inverse]


def step_episodes(first_steps: np.ndarray) -> np.ndarray:
    """Which episode each step of a rollout belongs to, as one id per step (T * N,) in row-major order.

    ``first_steps`` (T, N) is nonzero where slot ``j``'s step ``t`` is the first of a new episode (PPO's
    ``dones``: the previous step ended one). Ids are distinct across slots.
    """
    first_steps = np.asarray(first_steps)
    if first_steps.ndim != 2:
        raise ValueError(f"expected first_steps of shape (T, N), received shape {first_steps.shape}")
    t, n = first_steps.shape
    return (np.cumsum(first_steps != 0, axis=0) * n + np.arange(n)).reshape(t * n)


def episode_minibatches(rows: np.ndarray, n_minibatches: int, rng: np.random.Generator) -> list[np.ndarray]:
    """A rollout's step indices in ``n_minibatches`` minibatches of whole episodes.

    ``rows`` (B,) names each step's episode. The episodes are shuffled by ``rng`` and dealt into
    ``n_minibatches`` groups of as equal a count as they divide (fewer groups if there are fewer episodes),
    so every step lands in exactly one minibatch with the rest of its episode. With ``--context
    transformer`` a minibatch then needs the transformer on its own episodes' examples only, not on nearly
    every episode of the rollout, as random steps do (cleanrl's recurrent PPO minibatches whole env
    trajectories for the same reason).

    Raises:
        ValueError: ``rows`` is not a 1-D integer array, or ``n_minibatches`` < 1.
    """
    rows = np.asarray(rows)
    if rows.ndim != 1 or not np.issubdtype(rows.dtype, np.integer):
        raise ValueError(f"expected rows as a 1-D integer array, received {rows.dtype} of shape {rows.shape}")
    if n_minibatches < 1:
        raise ValueError(f"expected n_minibatches >= 1, received {n_minibatches}")
    episodes = np.unique(rows)
    rng.shuffle(episodes)
    groups = np.array_split(episodes, min(n_minibatches, len(episodes)))
    return [np.flatnonzero(np.isin(rows, group)) for group in groups if len(group)]


def contexts_of_infos(net: ExampleSetTransformer, infos: Sequence[Mapping[str, Any]], device) -> torch.Tensor:
    """The context (B, c) of single-env reset infos (an evaluation's episodes)."""
    pairs = [examples_of(info) for info in infos]
    ex_x = torch.as_tensor(np.stack([x for x, _ in pairs]), device=device)
    ex_y = torch.as_tensor(np.stack([y for _, y in pairs]), device=device)
    return net(ex_x, ex_y)
