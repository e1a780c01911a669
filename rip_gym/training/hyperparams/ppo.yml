# PPO's default hyperparameters on rip-gym's env, in rl_zoo3's format: `rip-gym train ppo` reads
# them (rip_gym.training.hyperparameters), and so does
#   python -m rl_zoo3.train --algo ppo --env RotaryInvertedPendulum-v1 --gym-packages rip_gym --conf-file THIS
# n_timesteps and n_envs are rip-gym train's --steps and --num-envs; the rest are keywords of SB3's class.
#
# At dt = 5 ms, gamma = 0.99 looks 100 steps (0.5 s, one period of the hanging pendulum) ahead, the
# time scale of a pump of the swing-up. policy_kwargs is a YAML mapping, which rl_zoo3 passes on as
# it is (it evaluates a string of Python), so that rip-gym reads it without evaluating code.
#
# RotaryInvertedPendulum-v0 (the env before the calibration study, on which the shipped ppo.zip was
# trained) has the same hyperparameters.
RotaryInvertedPendulum-v1: &defaults
  n_timesteps: 2000000
  # Many envs: PPO's rollouts are cheap on rip-gym's native vector env.
  n_envs: 32
  policy: MlpPolicy
  learning_rate: 3.0e-4
  # 256 steps (1.28 s, a swing-up's length) from each of 32 envs: 8192 a rollout.
  n_steps: 256
  batch_size: 512
  n_epochs: 10
  gamma: 0.99
  gae_lambda: 0.95
  clip_range: 0.2
  ent_coef: 0.0
  policy_kwargs:
    net_arch: [64, 64]
RotaryInvertedPendulum-v0: *defaults
