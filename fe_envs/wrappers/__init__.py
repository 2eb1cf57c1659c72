"""Wrappers that give agents task information: function-encoder coefficients, or the baselines."""

from fe_envs.wrappers.context import NoContextWrapper, TaskContextWrapper, with_context
from fe_envs.wrappers.function_encoding import FunctionEncodingWrapper
from fe_envs.wrappers.goal import GoalObservationWrapper
from fe_envs.wrappers.spec import FunctionSpec

__all__ = [
    "FunctionEncodingWrapper",
    "FunctionSpec",
    "GoalObservationWrapper",
    "NoContextWrapper",
    "TaskContextWrapper",
    "with_context",
]
