"""Tracking as a reinforcement-learning task: the Gymnasium environment ``biotrack/Tracking-v0``.

Importing this module registers it (extra ``biotrack[gym]``)::

    import gymnasium
    import biotrack.gym
    env = gymnasium.make("biotrack/Tracking-v0", scenario="line-noise")
    envs = gymnasium.make_vec("biotrack/Tracking-v0", num_envs=1024, vectorization_mode="vector_entry_point")

(or ``gymnasium.make("biotrack.gym:biotrack/Tracking-v0")``, which imports it). One robot on a scenario
(a shipped name, a TOML file or a ``Scenario``, with ``overrides`` as the CLI's ``--set``): its
reference, noise, filter, plant, sensor, faults and limits as the scenario says, run by the compiled cycle
of ``sim.cycle`` (command -> world_step -> estimate), one step of the scenario's dt per step. Every sensor
(``biotrack.sensors``: the pose, a position, landmarks, at their own rate and delay), and the filter
predicting with the command or the wheel odometry (``filter.input``).

- Observation (float32, 7): the body-frame error (e_X, e_Y, e_theta) (2.55) of the filter's estimate
  against the reference P_d(t_k), conditioned as the laws take it (``control.base.condition_error``) and
  held to +-max_error (m) and +-pi; the reference's v_d, w_d (2.57-2.58) and the previous command sent
  (v, w), held to +-v_max, +-w_max (a NaN is observed as 0).
- Action (float32, 2) in [-1, 1]^2: with ``action="residual"`` (dv, dw) = action * residual_scale added
  to the command of the scenario's law (the bioinspired one of the shipped scenarios); with
  ``action="direct"`` (v, w) = action * (v_max, w_max). Either is then held to the scenario's limits; a
  command beyond ``control.limits.MAX_SPEED`` or not finite is never sent (the robot stops, the episode
  terminates).
- Reward after step k: -(position_weight |p_d - p|^2 + heading_weight e_theta^2 + command_weight
  ((v_k - v_k-1)^2 + (w_k - w_k-1)^2)), from the true pose p at t_k+1 (m^2, rad^2, per step); |p_d - p|^2
  held at max_error^2.
- Terminated when the true position error exceeds max_error (or the robot was stopped); truncated at
  the scenario's T (T / dt steps).
- ``info``: ``true_pose``, ``estimate`` (the filter's), ``command`` (sent), ``status`` (the filter's
  ``StepStatus`` code of the step), ``run`` (the run id of the episode) and ``step``.
- Seeds: after ``reset(seed=s)``, the i-th reset since (that one the 0th) is run i of ``simulate(scenario,
  seed=s)``: same noise, same start, and with a zero residual the same poses, estimates and commands.
- Rendering (``render_mode``): "rgb_array", a frame of the animation's drawing (``gym.render``); "human",
  that frame in a window.
- The vector env: gymnasium's autoreset modes (``autoreset_mode``, declared in its metadata) and
  ``reset(options={"reset_mask": mask})``; ``biotrack.gym.sb3.TrackingVecEnv`` is it as Stable-Baselines3's
  ``VecEnv`` (extra ``biotrack[rl]``).
"""

INSTALL = "pip install 'biotrack[gym]'"

try:
    import gymnasium
except ImportError as exc:
    raise ImportError(f"biotrack.gym needs Gymnasium ({exc}): {INSTALL}") from None

from .env import TrackingEnv, TrackingVectorEnv  # noqa: E402

ID = "biotrack/Tracking-v0"

__all__ = ["ID", "INSTALL", "TrackingEnv", "TrackingVectorEnv"]

if ID not in gymnasium.registry:
    gymnasium.register(id=ID, entry_point="biotrack.gym.env:TrackingEnv", vector_entry_point="biotrack.gym.env:TrackingVectorEnv")
