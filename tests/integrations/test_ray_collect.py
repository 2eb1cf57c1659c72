"""`fe-envs collect --ray`: one dataset for any worker count, errors with their message, no partial files."""

import numpy as np
import pytest

ray = pytest.importorskip("ray", reason="the Ray tests need the extra: pip install 'fe-envs[ray]'")

from fe_envs import cli  # noqa: E402
from fe_envs.collect import CollectWorkerError, collect, load  # noqa: E402
from fe_envs.envs.half_cheetah_hip import HalfCheetahHiPEnv  # noqa: E402


@pytest.fixture(scope="module", autouse=True)
def local_ray():
    ray.init(num_cpus=2, include_dashboard=False, log_to_driver=False)
    yield
    ray.shutdown()


@pytest.mark.parametrize(
    ("env_id", "n_ood"), [("fe/HalfCheetahHiP-v0", 2), ("fe/TagPO-v0", 0)], ids=["cheetah", "tag"]
)
def test_one_and_two_workers_give_the_same_dataset(env_id, n_ood):
    one = collect(
        env_id, 7, 30, None, n_ood_functions=n_ood, seed=3, use_ray=True, num_workers=1, progress=False
    )
    two = collect(
        env_id, 7, 30, None, n_ood_functions=n_ood, seed=3, use_ray=True, num_workers=2, progress=False
    )
    assert sorted(one) == sorted(two)
    for key in one:
        np.testing.assert_array_equal(one[key], two[key], err_msg=key)
        assert one[key].dtype == two[key].dtype
    assert (
        one["y"].shape[:2] == (7, 30) and one["task"].shape[0] == 7 and str(one["seeding"]) == "per-function"
    )
    assert len({y.tobytes() for y in one["y"]}) == 7  # every function its own seed
    other = collect(
        env_id, 7, 30, None, n_ood_functions=n_ood, seed=4, use_ray=True, num_workers=2, progress=False
    )
    assert not np.array_equal(other["y"], one["y"])


def test_cheetah_outputs_are_the_dynamics_of_the_recorded_task():
    data = collect("fe/HalfCheetahHiP-v0", 3, 25, None, seed=0, use_ray=True, num_workers=2, progress=False)
    env = HalfCheetahHiPEnv(n_example_points=0)
    for f in range(3):
        env.reset(options={"hidden_params": data["task"][f]})
        np.testing.assert_allclose(env.simulate_transitions(data["x"]), data["y"][f], rtol=1e-4, atol=1e-4)


def test_the_command_line_writes_a_dataset_and_reports_progress(tmp_path, capsys):
    path = tmp_path / "tag.npz"
    assert cli.main(["collect", "fe/TagPO-v0", "--out", str(path), "--functions", "4", "--points", "20",
                     "--ray", "--num-workers", "2"]) == 0  # fmt: skip
    captured = capsys.readouterr()
    assert "4/4" in captured.err  # the progress bar counts functions as they complete
    data = load(path)
    assert data["x"].shape == (4, 20, 2) and str(data["seeding"]) == "per-function"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["tag.npz"]


def test_a_worker_error_is_reported_with_its_message_and_nothing_is_written(tmp_path, capsys):
    path = tmp_path / "pacman.npz"
    # The grid of example goals needs a square count: this fails in the workers, on their first functions.
    with pytest.raises(
        CollectWorkerError, match=r"on functions \d+\.\.\d+: ValueError: .*square n_example_points"
    ):
        collect("fe/MsPacmanGoal-v0", 4, 10, path, use_ray=True, num_workers=2, progress=False)
    assert list(tmp_path.iterdir()) == []  # no partial dataset, no temporary or lock file
    with pytest.raises(CollectWorkerError, match="unexpected keyword argument 'bogus'"):
        collect(
            "fe/TagPO-v0", 2, 5, path, use_ray=True, num_workers=1, progress=False, env_kwargs={"bogus": 1}
        )
    assert cli.main(["collect", "fe/MsPacmanGoal-v0", "--out", str(path), "--points", "10", "--ray"]) == 1
    assert "square n_example_points" in capsys.readouterr().err
    assert list(tmp_path.iterdir()) == []


def test_bad_worker_counts_are_refused_before_any_work(tmp_path, capsys):
    with pytest.raises(ValueError, match="the Ray cluster has 2"):
        collect("fe/TagPO-v0", 2, 5, None, use_ray=True, num_workers=3, progress=False)
    with pytest.raises(ValueError, match="num_workers needs use_ray=True"):
        collect("fe/TagPO-v0", 2, 5, None, num_workers=2)
    assert cli.main(["collect", "fe/TagPO-v0", "--out", str(tmp_path / "t.npz"), "--num-workers", "2"]) == 1
    assert "--num-workers needs --ray" in capsys.readouterr().err
