"""DQN + HER on the goal-observed view of a goal env: the baseline that SEES the goal (not zero-shot).

Stable-Baselines3's DQN with its `HerReplayBuffer`, on `fe_envs.wrappers.GoalObservationWrapper` of
fe/MsPacmanGoal: observations `{"observation": RAM, "achieved_goal": position, "desired_goal": goal}`
(scaled by 1/170), rewards recomputed for relabelled goals by the env's own reward (capture term
included). The agent is told its goal, where the function encoder (agents/dqn.py --context fe) only sees
example rewards: this is the upper-information reference of the paper's "DQN + HER", not a zero-shot
method. Every training and held-out goal is evaluated once, greedily, every `--eval-every` steps and at
the end; the JSON summary has agents/dqn.py's layout.

The paper's DQN settings where SB3 has them: lr 5e-4, gamma 0.9, tau 0.05, batch 128, a 100k buffer,
5,000 uniform steps, a training cycle of 40 gradient steps every 100 env steps and one soft target
update per cycle (SB3 updates the target every `target_update_interval` env steps: 100, between two
cycles' gradient steps); time-outs bootstrap, captures and successes end the return (SB3's
`handle_timeout_termination`). HER: 4 relabelled goals per real one, "future" strategy (SB3's
defaults), relabelling rewards only: an episode that ended for its own goal stays ended.
What SB3's DQN does differently from the paper's (and from agents/dqn.py): the TD target is the target
network's max by default (`--target boltzmann`: the paper's expectation under the Boltzmann policy, by
the small subclass below), the loss is Huber (not squared), exploration is epsilon-greedy by default
(`--exploration boltzmann`: the paper's softmax of Q / temperature, the same subclass), evaluation is
greedy and Boltzmann-sampled at the temperature (the paper's; `train_boltzmann`, `test_boltzmann`, as
agents/dqn.py), and the policy's random draws come from SB3's global numpy and
torch generators, seeded by `--seed`.

Checkpoints (`--save-model`): `<run_dir>/checkpoint.pt` holds the run's log and arguments and SB3's model
and replay buffer (`SB3State`); `--resume` it to go on to the same or a larger budget. The networks,
optimiser, step counters (exploration schedule, target cadence) and buffer continue exactly; the
interrupted episode is lost and SB3's random streams restart from a seed of their own, so what follows
is not what an uninterrupted run would have done.

    python agents/her_dqn.py --env-id fe/MsPacmanGoal-v1 --obs-type ram --total-timesteps 250000
"""

import io
import os
from dataclasses import dataclass
from typing import Any, Literal

import gymnasium as gym
import numpy as np
import torch
import torch.nn.functional as F
import tyro
from stable_baselines3 import DQN, HerReplayBuffer
from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.monitor import Monitor
from stable_baselines3.common.torch_layers import CombinedExtractor
from stable_baselines3.common.vec_env import DummyVecEnv

import fe_envs
from fe_envs import rl
from fe_envs.catalog import family_of
from fe_envs.rl.goals import boltzmann_actions, boltzmann_episodes, evaluate_goal_policy
from fe_envs.wrappers.goal import GoalObservationWrapper

gym.register_envs(fe_envs)


@dataclass
class Args(rl.RunArgs):
    """DQN + HER: the arguments every agent takes (fe_envs.rl.RunArgs), then SB3's DQN and HER's."""

    exp_name: str = os.path.basename(__file__)[: -len(".py")]
    """the name of this experiment"""
    context: Literal["goal"] = "goal"
    """what the agent is told about the task: the goal itself (`desired_goal`); it sees the goal"""
    checkpoint_every: int = 10_000
    """with --save-model: write `<run_dir>/checkpoint.pt` (the SB3 model, and the replay buffer unless
    --no-save-replay-buffer) every this many timesteps (0: only at the end)"""
    save_replay_buffer: bool = True
    """with --save-model: keep the replay buffer in the checkpoint (RAM at 100k transitions: about 45 MB;
    pixels: 5.6 GB, turn it off); without it a resumed run refills the buffer with `learning-starts`
    uniform steps before learning"""

    env_id: str = "fe/MsPacmanGoal-v1"
    """a goal env of the catalog (fe/MsPacmanGoal-*)"""
    obs_type: Literal["ram", "pixels"] = "ram"
    """the 128-byte RAM (an MLP on RAM / 255) or 4 stacked 84x84 frames (SB3's Nature CNN)"""

    total_timesteps: int = 250_000
    """total timesteps of the experiment (rounded down to whole training cycles)"""
    learning_rate: float = 5e-4
    """the learning rate of the optimizer"""
    buffer_size: int = 100_000
    """the replay memory buffer size"""
    gamma: float = 0.9
    """the discount factor gamma"""
    tau: float = 0.05
    """the target network update rate: target <- tau * online + (1 - tau) * target (Polyak 0.95)"""
    target_update_interval: int = 100
    """a soft target update every this many env steps (100 = --train-frequency: one per cycle)"""
    batch_size: int = 128
    """the batch size of sample from the replay memory (real and relabelled transitions together)"""
    max_grad_norm: float = 10.0
    """the maximum norm for the gradient clipping"""
    exploration: Literal["epsilon", "boltzmann"] = "epsilon"
    """epsilon-greedy, linearly annealed (SB3's), or Boltzmann: softmax of Q / temperature (the paper's)"""
    start_e: float = 1.0
    """epsilon-greedy: the starting epsilon for exploration"""
    end_e: float = 0.05
    """epsilon-greedy: the ending epsilon for exploration"""
    exploration_fraction: float = 0.2
    """epsilon-greedy: the fraction of `total-timesteps` it takes from start-e to go end-e"""
    temperature: float = 0.1
    """Boltzmann exploration and the Boltzmann TD target: the temperature"""
    target: Literal["max", "boltzmann"] = "max"
    """TD target: max_a Q_target(s', a) (SB3's), or sum_a softmax(Q(s', a) / temperature) Q_target(s', a)
    (the paper's, agents/dqn.py's default)"""
    learning_starts: int = 5_000
    """timestep to start learning (actions are uniform until then)"""
    train_frequency: int = 100
    """a training cycle every this many env steps (the paper's: 2 rollouts of 50 steps)"""
    gradient_steps: int = 40
    """gradient steps per training cycle"""
    net_arch: tuple[int, ...] = (256, 256, 64)
    """hidden layer widths of the Q-network (agents/dqn.py's: 2 x 256, then 64)"""
    n_sampled_goal: int = 4
    """HER: relabelled transitions per real one (a fraction 1 - 1/(1 + k) of each batch is relabelled)"""
    goal_selection_strategy: Literal["future", "final", "episode"] = "future"
    """HER: where the relabelled goals come from (achieved goals of the same episode)"""

    eval_every: int = 10_000
    """evaluate every this many timesteps (0: only at the end), on every goal of every split once,
    `eval-episodes` envs stepped together (rounded up to whole training cycles)"""
    eval_boltzmann_episodes: int | None = None
    """also evaluate the Boltzmann policy at --temperature (the paper's), this many episodes per goal;
    unset: 3 on fe/MsPacmanGoal-v2, else 0 (greedy only, as before the flag)"""


class StepInfo(gym.Wrapper):
    """Keeps only ``keys`` of each step's info: the replay buffer stores every step's info and HER
    deep-copies those of each sampled batch, which with the env's full info (positions, the task, the
    nested function sample) took most of a gradient step's time."""

    def __init__(self, env: gym.Env, keys: tuple[str, ...]) -> None:
        super().__init__(env)
        self.keys = keys

    def step(self, action: Any):
        obs, reward, terminated, truncated, info = self.env.step(action)
        return obs, reward, terminated, truncated, {key: info[key] for key in self.keys}


STEP_INFO = ("caught", "is_success", "distance")
"""What a step's info keeps: the capture (the reward for another goal), success and distance (logged)."""


def make_env(env_id: str, args: Args, kwargs: dict[str, Any], video_dir: str | None = None):
    """A thunk making the goal-observed view of one env: ``gym.make`` (no example data: HER reads the
    goal), ``GoalObservationWrapper``, then ``StepInfo``; with ``video_dir``, ``RecordVideo`` on the
    raw env."""

    def thunk() -> gym.Env:
        make_kwargs = {**kwargs, "obs_type": args.obs_type, "n_example_points": 0}
        if args.max_episode_steps is not None:
            make_kwargs["max_episode_steps"] = args.max_episode_steps
        if video_dir is None:
            env = gym.make(env_id, **make_kwargs)
        else:
            env = gym.make(env_id, render_mode="rgb_array", **make_kwargs)
            env = gym.wrappers.RecordVideo(env, video_dir, disable_logger=True)
        return StepInfo(GoalObservationWrapper(env), STEP_INFO)

    return thunk


class RAMExtractor(CombinedExtractor):
    """SB3's Dict extractor (each key flattened, then concatenated) with the RAM bytes scaled to [0, 1]:
    SB3 scales images only, and the replay buffer keeps the RAM as uint8."""

    def forward(self, observations: dict[str, torch.Tensor]) -> torch.Tensor:
        return super().forward({**observations, "observation": observations["observation"] / 255.0})


class BoltzmannDQN(DQN):
    """SB3's DQN with the paper's Boltzmann choices as options: exploring with a ~ softmax(Q(s, ·) / T)
    (``boltzmann_exploration``; deterministic actions stay greedy) and the TD target's value of s' as
    the expectation of the target network's values under the online network's Boltzmann policy
    (``boltzmann_target``, as agents/dqn.py's ``--target boltzmann``) instead of their max. The
    attributes are saved with the model."""

    temperature: float = 0.1
    boltzmann_exploration: bool = True
    boltzmann_target: bool = False

    def predict(self, observation, state=None, episode_start=None, deterministic: bool = False):
        if deterministic or not self.boltzmann_exploration:
            return super().predict(observation, state, episode_start, deterministic)
        obs, vectorized = self.policy.obs_to_tensor(observation)
        with torch.no_grad():
            q_values = self.q_net(obs)
        actions = torch.distributions.Categorical(logits=q_values / self.temperature).sample().cpu().numpy()
        return (actions if vectorized else actions[0]), state

    def train(self, gradient_steps: int, batch_size: int = 100) -> None:
        """SB3's gradient steps (Huber loss, gradient clipping), with the Boltzmann target if asked."""
        if not self.boltzmann_target:
            return super().train(gradient_steps, batch_size)
        self.policy.set_training_mode(True)
        self._update_learning_rate(self.policy.optimizer)
        losses = []
        for _ in range(gradient_steps):
            batch = self.replay_buffer.sample(batch_size, env=self._vec_normalize_env)
            with torch.no_grad():
                weights = torch.softmax(self.q_net(batch.next_observations) / self.temperature, dim=1)
                next_value = (weights * self.q_net_target(batch.next_observations)).sum(1, keepdim=True)
                discounts = getattr(batch, "discounts", None)  # n-step buffers' gamma ** n
                discounts = self.gamma if discounts is None else discounts
                target = batch.rewards + (1 - batch.dones) * discounts * next_value
            chosen = self.q_net(batch.observations).gather(1, batch.actions.long())
            loss = F.smooth_l1_loss(chosen, target)
            self.policy.optimizer.zero_grad()
            loss.backward()
            torch.nn.utils.clip_grad_norm_(self.policy.parameters(), self.max_grad_norm)
            self.policy.optimizer.step()
            losses.append(loss.item())
        self._n_updates += gradient_steps
        self.logger.record("train/n_updates", self._n_updates, exclude="tensorboard")
        self.logger.record("train/loss", float(np.mean(losses)))


def check_goal_env(env_id: str) -> None:
    """Refuses an env without goals: HER needs achieved and desired goals and the env's reward for them."""
    family = family_of(env_id)
    if rl.evaluation_goals(env_id) is None:
        raise ValueError(
            f"her_dqn.py needs a goal env (achieved and desired goals, e.g. fe/MsPacmanGoal-v1); received "
            f"--env-id {env_id} (family {family.name!r}, which has no goal set)"
        )


def new_model(args: Args, venv: DummyVecEnv, device: torch.device) -> DQN:
    """SB3's DQN (or ``BoltzmannDQN``) with a ``HerReplayBuffer``, set as ``args`` say."""
    policy_kwargs: dict[str, Any] = {"net_arch": list(args.net_arch)}
    if args.obs_type == "ram":
        policy_kwargs["features_extractor_class"] = RAMExtractor
    boltzmann = args.exploration == "boltzmann"
    model = (BoltzmannDQN if boltzmann or args.target == "boltzmann" else DQN)(
        "MultiInputPolicy",
        venv,
        learning_rate=args.learning_rate,
        buffer_size=args.buffer_size,
        learning_starts=args.learning_starts,
        batch_size=args.batch_size,
        tau=args.tau,
        gamma=args.gamma,
        train_freq=(args.train_frequency, "step"),
        gradient_steps=args.gradient_steps,
        replay_buffer_class=HerReplayBuffer,
        # The env's reward for another goal needs each step's info["caught"] (the capture term),
        # which the buffer drops unless asked.
        replay_buffer_kwargs={
            "n_sampled_goal": args.n_sampled_goal,
            "goal_selection_strategy": args.goal_selection_strategy,
            "copy_info_dict": True,
        },
        target_update_interval=args.target_update_interval,
        exploration_fraction=args.exploration_fraction,
        exploration_initial_eps=0.0 if boltzmann else args.start_e,
        exploration_final_eps=0.0 if boltzmann else args.end_e,
        max_grad_norm=args.max_grad_norm,
        policy_kwargs=policy_kwargs,
        seed=args.seed,
        device=device,
        verbose=0,
    )
    if isinstance(model, BoltzmannDQN):
        model.temperature = args.temperature
        model.boltzmann_exploration = boltzmann
        model.boltzmann_target = args.target == "boltzmann"
    return model


def tensor_of(write) -> torch.Tensor:
    """What ``write(file)`` writes, as a uint8 tensor: it travels in a ``weights_only`` checkpoint."""
    buffer = io.BytesIO()
    write(buffer)
    return torch.frombuffer(bytearray(buffer.getvalue()), dtype=torch.uint8)


def file_of(tensor: torch.Tensor) -> io.BytesIO:
    return io.BytesIO(tensor.numpy().tobytes())


class SB3State:
    """The SB3 part of the run's checkpoint: ``model.save``'s zip and, optionally,
    ``save_replay_buffer``'s pickle, as uint8 tensors inside ``checkpoint.pt`` (one file, written
    atomically). Loading makes ``model`` from them; without a saved buffer the resumed model collects
    ``learning_starts`` new uniform steps before its next gradient step (HER samples whole episodes).

    Both are pickles (SB3's format): resume only checkpoints you made.
    """

    def __init__(
        self, model: DQN, venv: DummyVecEnv, device: torch.device, with_buffer: bool, refill: int
    ) -> None:
        self.model, self.venv, self.device = model, venv, device
        self.with_buffer, self.refill = with_buffer, refill

    def state_dict(self) -> dict[str, torch.Tensor]:
        state = {"model": tensor_of(self.model.save)}
        if self.with_buffer:
            state["replay_buffer"] = tensor_of(self.model.save_replay_buffer)
        return state

    def load_state_dict(self, state: dict[str, torch.Tensor]) -> None:
        model = type(self.model).load(file_of(state["model"]), env=self.venv, device=self.device)
        if "replay_buffer" in state:
            # The interrupted episode is cut where the checkpoint was taken (HER samples within episodes).
            model.load_replay_buffer(file_of(state["replay_buffer"]), truncate_last_traj=True)
        else:
            model.learning_starts = model.num_timesteps + self.refill
        self.model = model


class RunCallback(BaseCallback):
    """Ties SB3's loop to the run: logs every episode, and after a training cycle (at the start of the
    next rollout: the cycle's gradient steps done, its transitions stored) prints progress, evaluates
    and checkpoints as due."""

    def __init__(self, run: rl.Run, args: Args, total: int, evaluate, checkpoint) -> None:
        super().__init__()
        self.run, self.args, self.total = run, args, total
        self.evaluate, self.checkpoint = evaluate, checkpoint
        self.last = 0  # the step of the last cycle boundary seen

    def _on_training_start(self) -> None:
        self.last = self.num_timesteps

    def _on_step(self) -> bool:
        for info in self.locals["infos"]:
            if "episode" in info:  # Monitor's, on the episode's last step
                episode = {"r": [info["episode"]["r"]], "l": [info["episode"]["l"]]}
                self.run.log.record_episodes(
                    self.run.writer,
                    {"final_info": {"_episode": [True], "episode": episode}},
                    self.num_timesteps,
                )
                self.run.writer.add_scalar("charts/success", float(info["is_success"]), self.num_timesteps)
        return True

    def _on_rollout_start(self) -> None:
        step, last = self.num_timesteps, self.last
        self.last = step
        if step == last or step >= self.total:  # the first rollout; the end is after learn returns
            return

        def crossed(every: int) -> bool:
            return every > 0 and step // every > last // every

        writer = self.run.writer
        if crossed(10 * self.args.train_frequency):  # every 10 cycles: 1,000 steps at the paper's 100
            loss = self.model.logger.name_to_value.get("train/loss")
            if loss is not None:
                writer.add_scalar("losses/td_loss", loss, step)
            if self.args.exploration == "epsilon":
                writer.add_scalar("charts/epsilon", self.model.exploration_rate, step)
            self.run.report(step, self.total)
        if crossed(self.args.eval_every):
            self.evaluate(step)
        if self.args.save_model and crossed(self.args.checkpoint_every):
            self.checkpoint(step)


if __name__ == "__main__":
    args = tyro.cli(Args)
    check_goal_env(args.env_id)
    device, resumed, cycles_done = rl.load_resumed(args)
    unit = f"training cycle ({args.train_frequency} env steps)"
    cycles = rl.plan_iterations(args.total_timesteps, args.train_frequency, unit, cycles_done)
    total = cycles * args.train_frequency
    # A resumed run without a saved buffer refills it for learning-starts steps (SB3State).
    start_step = cycles_done * args.train_frequency
    refill = 0 if resumed is None or args.save_replay_buffer else args.learning_starts
    learning_from = max(args.learning_starts, start_step + refill)
    if total <= learning_from:
        raise ValueError(
            f"--total-timesteps {args.total_timesteps} ({total} env steps) is not larger than step "
            f"{learning_from}, where learning starts (--learning-starts {args.learning_starts}; a resumed "
            "run without a saved buffer: from the checkpoint's step): the Q-network would never be trained"
        )
    run = rl.Run.start(args, device, resumed)  # TensorBoard (a new run, or the resumed one), seeds

    family = family_of(args.env_id)
    video_dir = os.path.join(run.run_dir, "videos") if args.capture_video else None
    # SB3's own wrappers, shown: Monitor (episode statistics in info["episode"]), then its vector env.
    venv = DummyVecEnv([lambda: Monitor(make_env(args.env_id, args, family.train_kwargs, video_dir)())])
    goals = rl.evaluation_goals(args.env_id)
    goal_evals = {
        name: rl.GoalEvaluation(
            make_env(split_id or args.env_id, args, kwargs), goals[name], args.eval_episodes
        )
        for name, (split_id, kwargs) in rl.chosen_splits(args, family.eval_splits).items()
    }

    # On resume, restore replaces the model with the checkpoint's (and its buffer, if saved).
    state = SB3State(
        new_model(args, venv, device), venv, device, args.save_replay_buffer, args.learning_starts
    )
    global_step, env_seed = run.restore({"sb3": state})
    model = state.model
    if model.num_timesteps != global_step:
        raise ValueError(
            f"the checkpoint's model is at step {model.num_timesteps}, its run at step {global_step}"
        )
    if resumed:  # new episodes and new random draws, from a seed of their own (the envs are not saved)
        model.set_random_seed(env_seed)

    def run_evaluation(step: int) -> dict:  # greedy, and the paper's Boltzmann policy (fe_envs.rl.goals)
        def policy(temperature, rng):  # the model reads the goal from the observation
            def act(obs, _reset_infos: list[dict]) -> np.ndarray:
                if temperature is None:
                    return model.predict(obs, deterministic=True)[0]
                with torch.no_grad():
                    q = model.q_net(model.policy.obs_to_tensor(obs)[0])
                return boltzmann_actions(q, temperature, rng)

            return act

        seed = args.seed + rl.EVAL_SEED_OFFSET
        episodes = boltzmann_episodes(args)  # unset: the paper's mode beside greedy on v2 only
        result = evaluate_goal_policy(goal_evals, policy, seed, args.temperature, episodes, step)
        return run.log.record_eval(run.writer, result, step)

    def save(step: int) -> None:
        run.save(step, step // args.train_frequency, {"sb3": state})

    callback = RunCallback(run, args, total, run_evaluation, save)
    model.learn(
        total - global_step, callback=callback, log_interval=None, reset_num_timesteps=resumed is None
    )
    global_step = model.num_timesteps
    final_eval = run_evaluation(global_step)
    if args.save_model:
        save(global_step)
    run.finish(model.policy, global_step, final_eval, [venv, *goal_evals.values()])
