"""What the agents in ``agents/`` share, each module named for its job; the algorithms stay in the agents.

=================== ==========================================================================================
``args``            ``RunArgs``, the flags every agent takes; the one-line report of a setup mistake
``environments``    the agent's envs from the catalog (the whole wrapper stack), its evaluation envs, encoder
``run``             ``Run``: one process's part of a run, tying the modules below together
``run_folder``      a run's own folder, and its files held against other processes while it lives
``tracking``        TensorBoard (W&B with ``--track``), the log of episodes and evaluations
``checkpoint``      the step budget, checkpoints, resuming exactly (``ActionHistory``)
``summary``         the trained model's file and the JSON summary
``goals``           goal families (Ms. Pac-Man): relabelling stored transitions, every-goal evaluation
``tag_evaluation``  tag: every runner of a split played equally often, and the reference taggers' returns
``learned_context`` the transformer context trained by the RL loss
``normalization``   running observation statistics and the discounted return's scale (PPO's normalisation)
=================== ==========================================================================================

The agents import this package as ``from fe_envs import rl`` and call ``rl.<name>``; the names below are
those they use. Evaluation of any policy (an SB3 model, a callable) on a family's standard splits is
``fe_envs.evaluation``'s.
"""

from fe_envs.rl.args import RunArgs, setup_errors_in_one_line
from fe_envs.rl.checkpoint import (
    CHECKPOINT_FORMAT,
    ActionHistory,
    Stateful,
    load_checkpoint,
    plan_iterations,
    restore,
    resume_seed,
    save_checkpoint,
)
from fe_envs.rl.environments import (
    EVAL_SEED_OFFSET,
    chosen_splits,
    env_kwargs,
    evaluate,
    load_run_encoder,
    make_env,
    make_run_envs,
    make_vec,
    observation_layout,
    split_obs,
    stack_observations,
)
from fe_envs.rl.goals import (
    GoalEvaluation,
    GoalRelabeller,
    evaluation_goals,
    goal_evaluations,
    make_relabeller,
    split_goals,
    step_goal_info,
)
from fe_envs.rl.learned_context import (
    TRANSFORMER_EXAMPLES,
    EpisodeContexts,
    ExampleSetTransformer,
    TransformerArgs,
    contexts_of_infos,
    episode_minibatches,
    step_episodes,
    vector_reset_infos,
)
from fe_envs.rl.normalization import ReturnNormalizer, RunningMeanStd
from fe_envs.rl.run import Run, load_resumed
from fe_envs.rl.run_folder import CHECKPOINT_NAME, hold_run, make_run_dir
from fe_envs.rl.summary import save_model, write_summary
from fe_envs.rl.tag_evaluation import RunnerEvaluation, runner_evaluations
from fe_envs.rl.tracking import RunLog, eval_line, open_run

__all__ = [
    "CHECKPOINT_FORMAT",
    "CHECKPOINT_NAME",
    "EVAL_SEED_OFFSET",
    "TRANSFORMER_EXAMPLES",
    "ActionHistory",
    "EpisodeContexts",
    "ExampleSetTransformer",
    "GoalEvaluation",
    "GoalRelabeller",
    "ReturnNormalizer",
    "Run",
    "RunArgs",
    "RunningMeanStd",
    "RunLog",
    "RunnerEvaluation",
    "Stateful",
    "TransformerArgs",
    "contexts_of_infos",
    "chosen_splits",
    "env_kwargs",
    "episode_minibatches",
    "eval_line",
    "evaluate",
    "evaluation_goals",
    "goal_evaluations",
    "hold_run",
    "load_checkpoint",
    "load_resumed",
    "load_run_encoder",
    "make_env",
    "make_relabeller",
    "make_run_dir",
    "make_run_envs",
    "make_vec",
    "observation_layout",
    "open_run",
    "plan_iterations",
    "restore",
    "resume_seed",
    "runner_evaluations",
    "save_checkpoint",
    "save_model",
    "setup_errors_in_one_line",
    "split_goals",
    "split_obs",
    "stack_observations",
    "step_episodes",
    "step_goal_info",
    "vector_reset_infos",
    "write_summary",
]
