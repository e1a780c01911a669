# TD3's default hyperparameters on rip-gym's env, in rl_zoo3's format: `rip-gym train td3` reads
# them (rip_gym.training.hyperparameters), and so does
#   python -m rl_zoo3.train --algo td3 --env RotaryInvertedPendulum-v1 --gym-packages rip_gym --conf-file THIS
# n_timesteps and n_envs are rip-gym train's --steps and --num-envs; noise_type and noise_std are
# its action_noise (`--hp action_noise=SIGMA`); the rest are keywords of SB3's class.
#
# At dt = 5 ms, gamma = 0.99 looks 100 steps (0.5 s, one period of the hanging pendulum) ahead, the
# time scale of a pump of the swing-up; the replay buffer holds a whole 200k-step run, so nothing
# is forgotten; 5000 steps (5 episodes) of uniformly random torque seed it with swings before
# learning. policy_kwargs is a YAML mapping, which rl_zoo3 passes on as it is (it evaluates a
# string of Python), so that rip-gym reads it without evaluating code.
#
# RotaryInvertedPendulum-v0 (the env before the calibration study) has the same hyperparameters.
RotaryInvertedPendulum-v1: &defaults
  n_timesteps: 200000
  # Few envs: an off-policy method's cost is its updates.
  n_envs: 4
  policy: MlpPolicy
  learning_rate: 1.0e-3
  buffer_size: 200000
  learning_starts: 5000
  batch_size: 256
  tau: 0.005
  gamma: 0.99
  train_freq: 1
  gradient_steps: 2
  # Exploration: Gaussian noise of standard deviation 0.1 on the normalized torque.
  noise_type: normal
  noise_std: 0.1
  policy_kwargs:
    net_arch: [256, 256]
RotaryInvertedPendulum-v0: *defaults
