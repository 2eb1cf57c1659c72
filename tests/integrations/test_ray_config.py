"""fe_envs.integrations.ray.check_env_config: each env_config key checked; errors name key, type and value."""

import pytest

from fe_envs.integrations.ray import check_env_config, tag_po_env

TAG = "fe/TagPO-v0"


INT_OR_NONE = "to be None or an int, received"
BOOL = "to be True or False, received"
KWARGS = "to be a dict of keyword arguments \\(str keys\\), received"


@pytest.mark.parametrize(
    ("env_config", "error", "message"),
    [
        # Each was accepted or failed with Python's own words before.
        ({"torch_threads": 2.7}, TypeError, f"torch_threads'] {INT_OR_NONE} float 2.7"),
        ({"torch_threads": "2"}, TypeError, f"torch_threads'] {INT_OR_NONE} str '2'"),
        ({"torch_threads": True}, TypeError, f"torch_threads'] {INT_OR_NONE} bool True"),
        ({"torch_threads": 0}, ValueError, r"torch_threads'] in \[1, 1024\] or None, received 0"),
        ({"keep_function_data": "no"}, TypeError, f"keep_function_data'] {BOOL} str 'no'"),
        ({"keep_function_data": 1}, TypeError, f"keep_function_data'] {BOOL} int 1"),
        ({"split": ["test"]}, ValueError, r"split'] in \['train', 'test', 'all'\] .*received \['test'\]"),
        ({"fe_kwargs": "normalize"}, TypeError, f"fe_kwargs'] {KWARGS} str 'normalize'"),
        ({"env_kwargs": [("n_example_points", 3)]}, TypeError, f"env_kwargs'] {KWARGS} list"),
        ({"env_kwargs": {1: 2}}, TypeError, f"env_kwargs'] {KWARGS} dict"),
        ({"observation": 3}, TypeError, "observation'] to be a str, received int 3"),
        ({"context": ["fe"]}, ValueError, r"context'] in .*received \['fe'\]"),
    ],
)
def test_each_bad_value_is_refused_naming_key_type_and_value(env_config, error, message):
    with pytest.raises(error, match=rf"^expected env_config\['{message}"):
        check_env_config(TAG, env_config)


def test_a_string_env_config_is_refused():
    with pytest.raises(
        TypeError, match=r"^expected env_config to be a dict or None, received str 'context=fe'"
    ):
        check_env_config(TAG, "context=fe")


def test_defaults_are_filled_in():
    assert check_env_config(TAG, None) == {
        "context": "fe", "encoder": None, "split": None, "observation": "auto", "fe_kwargs": {},
        "env_kwargs": {}, "torch_threads": 1, "keep_function_data": False,
    }  # fmt: skip


def test_the_env_creator_checks_before_building():
    with pytest.raises(TypeError, match="torch_threads"):
        tag_po_env({"torch_threads": 2.7})
