"""The environment families of fe_envs, as plain data: the one place that knows each family.

Registration (``fe_envs/__init__.py``), the shipped encoders (``fe_envs.wrappers.pretrained``), the
encoder recipes (``fe-envs train-encoder``), the dataset tool (``fe-envs collect``), the agents' training
tasks and evaluation splits (``fe_envs.rl.environments``) and the registry-wide tests all read ``FAMILIES``.
Adding a family means one ``Family`` entry here, its env module in ``fe_envs/envs/``, its assets (the
shipped encoder ``fe_envs/assets/encoders/<name>.pt`` and its card) and its tests.

This module imports nothing heavy (no gymnasium, MuJoCo, ALE or torch): ``import fe_envs`` reads it.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any


@dataclass
class Recipe:
    """How the shipped encoder of one family is made (``fe-envs train-encoder ENV_ID``).

    Attributes:
        encoder: ``FunctionEncoder`` keyword arguments.
        n_functions: training functions (episodes with new tasks) collected.
        n_points: inputs per function.
        n_steps: gradient steps.
        functions_per_step: functions per gradient step.
        n_examples: example points per function and step (None: half of ``n_points``).
        n_queries: query points per function and step (None: the rest).
        lr: Adam's learning rate.
        env_kwargs: ``gym.make`` arguments of the training functions.
        test_env_kwargs: ``gym.make`` arguments of the held-out functions (empty: ``env_kwargs``).
        n_test_functions: held-out functions.
        ood: also measure the MSE on the family's OOD variant (``Family.ood_id``).
    """

    encoder: dict[str, Any]
    n_functions: int
    n_points: int
    n_steps: int
    functions_per_step: int = 10
    n_examples: int | None = None
    n_queries: int | None = None
    lr: float = 1e-3
    env_kwargs: dict[str, Any] = field(default_factory=dict)
    test_env_kwargs: dict[str, Any] = field(default_factory=dict)
    n_test_functions: int = 50
    ood: bool = False


@dataclass(frozen=True)
class Registration:
    """One registered id of a family: its ``gym.register`` arguments beyond the family's entry point.

    ``vector_entry_point`` (``"module:function"``) overrides the family's for this id only.
    """

    id: str
    max_episode_steps: int
    kwargs: Mapping[str, Any] = field(default_factory=dict)
    vector_entry_point: str | None = None


@dataclass(frozen=True)
class Family:
    """One environment family: what every part of fe_envs needs to know about it.

    Attributes:
        name: the family's short name; also the shipped encoder's file name (``assets/encoders/<name>.pt``).
        entry_point: ``"module:Class"`` of the environment (imported only when an env is made).
        registrations: the ids registered for the family; the first is its main id.
        n, m: the info contract's dims: ``function_data`` inputs x (n,) and outputs y (m,).
        task_dim: the size of ``info["task"]`` (and of ``env.unwrapped.task_space``).
        recipe: how its shipped encoder is trained.
        train_kwargs: ``gym.make`` arguments the agents train with (e.g. the training runners only).
        eval_splits: split name -> (env id, ``gym.make`` arguments) the agents evaluate on, zero-shot;
            an id of None is the id the agent trains on (any of the family's). ``"train"`` draws tasks
            from the training distribution with other seeds; the others are held out (tasks never
            trained on).
        ood_id: the id drawing out-of-distribution tasks on the same inputs, for ``collect``'s OOD
            functions and the recipe's OOD MSE; None when the family has none.
        fast_kwargs: ``gym.make`` arguments that give a cheap instance of every id for tests and tutorials
            (e.g. RAM observations instead of frames).
        agent_options: ``Args`` fields of the agents forwarded as ``gym.make`` arguments of the same
            name (e.g. DQN's ``obs_type`` for Ms. Pac-Man).
        vector_entry_point: ``"module:Class"`` of a batched vector env for ``gym.make_vec``, or None.
        square_examples: ``n_example_points`` must be a square (Ms. Pac-Man's grid of example points).
        agent_example_points: the agents' example points per reset for ``--context fe`` when
            ``--n-example-points`` is not given, where the env's own default is slow to encode on every
            reset (None: the env's default).
    """

    name: str
    entry_point: str
    registrations: tuple[Registration, ...]
    n: int
    m: int
    task_dim: int
    recipe: Recipe
    train_kwargs: Mapping[str, Any] = field(default_factory=dict)
    eval_splits: Mapping[str, tuple[str | None, Mapping[str, Any]]] = field(default_factory=dict)
    ood_id: str | None = None
    fast_kwargs: Mapping[str, Any] = field(default_factory=dict)
    agent_options: tuple[str, ...] = ()
    vector_entry_point: str | None = None
    square_examples: bool = False
    agent_example_points: int | None = None

    @property
    def ids(self) -> tuple[str, ...]:
        """Every registered id of the family, the main one first."""
        return tuple(r.id for r in self.registrations)


# Leagues v1 and v2: 121 (169) training runners to span, not 11: more basis functions, functions and steps
# than v0's. Held-out MSE on v1 falls with the basis size (32: 0.064, 64: 0.033, 128: 0.015, 256 with 800
# functions: 0.0058; assets/encoders/README.md, benchmarks/results/tag_encoder_trials.json).
TAG_LEAGUE_RECIPE = Recipe(
    encoder={"input_dim": 2, "output_dim": 5, "n_basis": 256, "hidden_size": 256, "n_layers": 3},
    n_functions=800,
    n_points=2000,
    n_steps=2000,
    n_examples=200,
    n_queries=800,
    test_env_kwargs={"adversary_set": "test"},
    n_test_functions=48,
)

FAMILIES: tuple[Family, ...] = (
    Family(
        name="half_cheetah_hip",
        entry_point="fe_envs.envs.half_cheetah_hip:HalfCheetahHiPEnv",
        registrations=(
            Registration("fe/HalfCheetahHiP-v0", 1000),
            Registration("fe/HalfCheetahHiP-OOD-v0", 1000, {"ranges": "ood"}),
            # gym.make_vec of this id batches every world on MuJoCo Warp (gym.make gives the CPU env,
            # its reference). A separate id: a vector entry point on the ids above would make it
            # make_vec's default, which refuses wrappers=.
            Registration(
                "fe/HalfCheetahHiP-Warp-v0",
                1000,
                vector_entry_point="fe_envs.envs.half_cheetah_hip_warp:make_warp_vector_env",
            ),
        ),
        n=23,
        m=17,
        task_dim=14,
        # Shared layout, 64 coefficients: compact enough to append to a 17-dim observation. The residual
        # variant (FE + MLP) was the paper's best system-identification model. A 128-wide trunk keeps
        # the wrapper's online encoding (one forward pass per step's sample) cheap next to the physics.
        recipe=Recipe(
            encoder={
                "input_dim": 23,
                "output_dim": 17,
                "n_basis": 64,
                "residual": True,
                "hidden_size": 128,
                "n_layers": 4,
            },
            n_functions=150,
            n_points=20000,
            n_steps=1500,
            n_examples=100,
            n_queries=400,
            ood=True,
        ),
        eval_splits={"train": (None, {}), "ood": ("fe/HalfCheetahHiP-OOD-v0", {})},
        ood_id="fe/HalfCheetahHiP-OOD-v0",
    ),
    Family(
        name="tag_po",
        entry_point="fe_envs.envs.tag:TagPOEnv",
        registrations=(Registration("fe/TagPO-v0", 50),),
        n=2,
        m=5,
        task_dim=16,
        # The paper's tag encoder: one vector-valued basis, 20 coefficients shared by the 5 action dims.
        # Trained on the league's training runners, measured on the held-out ones.
        recipe=Recipe(
            encoder={"input_dim": 2, "output_dim": 5, "n_basis": 20, "hidden_size": 256, "n_layers": 3},
            n_functions=100,
            n_points=2000,
            n_steps=1000,
            n_examples=200,
            n_queries=800,
            test_env_kwargs={"adversary_set": "test"},
            n_test_functions=20,
        ),
        train_kwargs={"adversary_set": "train"},
        eval_splits={
            "train": (None, {"adversary_set": "train"}),
            "test": (None, {"adversary_set": "test"}),
        },
        # The env's 10,000 runner actions take 0.32 s to encode at every reset on CPU (an agent at 130
        # steps/s instead of 370); 200 is what the tag studies give both the encoder and the transformer.
        agent_example_points=200,
        agent_options=("example_inputs",),
    ),
    # League v1 (fe/TagPO-v1): the same game against a league large enough to test runners never trained
    # against. Its own family: another league size (info["task"]) and its own encoder; v0 is as it was.
    Family(
        name="tag_po_v1",
        entry_point="fe_envs.envs.tag:TagPOEnv",
        registrations=(Registration("fe/TagPO-v1", 50, {"league_version": "v1"}),),
        n=2,
        m=5,
        task_dim=145,
        recipe=TAG_LEAGUE_RECIPE,
        train_kwargs={"adversary_set": "train"},
        eval_splits={
            "train": (None, {"adversary_set": "train"}),
            "test": (None, {"adversary_set": "test"}),
        },
        # The env's 10,000 runner actions take 0.32 s to encode at every reset on CPU (an agent at 130
        # steps/s instead of 370); 200 is what the tag studies give both the encoder and the transformer.
        agent_example_points=200,
        agent_options=("example_inputs",),
    ),
    # League v2 (fe/TagPO-v2): six held-out orbits and two validation orbits, so that choices are made
    # without the held-out runners (issue 28): 233 runners, 169 training, 16 validation, 48 held out. The v1
    # encoder's recipe, on v2's training runners.
    Family(
        name="tag_po_v2",
        entry_point="fe_envs.envs.tag:TagPOEnv",
        registrations=(Registration("fe/TagPO-v2", 50, {"league_version": "v2"}),),
        n=2,
        m=5,
        task_dim=233,
        recipe=TAG_LEAGUE_RECIPE,
        train_kwargs={"adversary_set": "train"},
        eval_splits={
            "train": (None, {"adversary_set": "train"}),
            "validation": (None, {"adversary_set": "validation"}),
            "test": (None, {"adversary_set": "test"}),
        },
        agent_example_points=200,
        agent_options=("example_inputs",),
    ),
    Family(
        name="ms_pacman_goal",
        entry_point="fe_envs.envs.ms_pacman_goal:MsPacmanGoalEnv",
        # v1 charges a capture so that it never pays better than trying; v0 (capture_steps=0) is kept.
        registrations=(
            Registration("fe/MsPacmanGoal-v1", 50),
            Registration("fe/MsPacmanGoal-v0", 50, {"capture_steps": 0}),
            # v2: the paper's 12-frame agent step (three 4-frame sub-steps), its own goal set and capture
            # cost.
            Registration("fe/MsPacmanGoal-v2", 50, {"sub_steps": 3}),
        ),
        n=2,
        m=1,
        task_dim=2,
        # Reward functions r(p) = -|p - goal|_1 on a 50 x 50 grid of positions; held-out goals for the test.
        recipe=Recipe(
            encoder={"input_dim": 2, "output_dim": 1, "n_basis": 32, "hidden_size": 128, "n_layers": 3},
            n_functions=200,
            n_points=2500,
            n_steps=1000,
            n_examples=250,
            n_queries=750,
            test_env_kwargs={"goal_set": "test", "obs_type": "ram"},
            n_test_functions=50,
            env_kwargs={"obs_type": "ram"},
        ),
        train_kwargs={"goal_set": "train"},
        eval_splits={
            "train": (None, {"goal_set": "train"}),
            "test": (None, {"goal_set": "test"}),
        },
        fast_kwargs={"obs_type": "ram", "function_data": "random"},
        agent_options=("obs_type",),
        square_examples=True,
    ),
    Family(
        name="pendulum_hip",
        entry_point="fe_envs.envs.pendulum_hip:PendulumHiPEnv",
        registrations=(
            Registration("fe/PendulumHiP-v0", 200),
            Registration("fe/PendulumHiP-OOD-v0", 200, {"ranges": "ood"}),
        ),
        n=4,
        m=3,
        task_dim=4,
        # Transitions of a 3-dim observation: a small basis that trains in well under a minute on one core.
        recipe=Recipe(
            encoder={"input_dim": 4, "output_dim": 3, "n_basis": 16, "hidden_size": 64, "n_layers": 2},
            n_functions=200,
            n_points=1000,
            n_steps=2000,
            n_examples=100,
            n_queries=400,
            n_test_functions=50,
        ),
        eval_splits={"train": (None, {}), "ood": ("fe/PendulumHiP-OOD-v0", {})},
        ood_id="fe/PendulumHiP-OOD-v0",
    ),
)

_BY_ID: dict[str, Family] = {env_id: family for family in FAMILIES for env_id in family.ids}


def family_of(env_id: str) -> Family:
    """The family ``env_id`` is registered in.

    Raises:
        ValueError: when no family registers ``env_id``.
    """
    try:
        return _BY_ID[env_id]
    except KeyError:
        raise ValueError(f"expected an fe_envs id, one of {sorted(_BY_ID)}; received {env_id!r}") from None


def all_ids() -> tuple[str, ...]:
    """Every id the catalog registers, in catalog order."""
    return tuple(_BY_ID)
