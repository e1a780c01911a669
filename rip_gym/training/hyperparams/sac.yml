# SAC's default hyperparameters on rip-gym's env, in rl_zoo3's format: `rip-gym train sac` reads
# them (rip_gym.training.hyperparameters), and so does
#   python -m rl_zoo3.train --algo sac --env RotaryInvertedPendulum-v1 --gym-packages rip_gym --conf-file THIS
# n_timesteps and n_envs are rip-gym train's --steps and --num-envs; the rest are keywords of SB3's class.
#
# At dt = 5 ms, gamma = 0.99 looks 100 steps (0.5 s, one period of the hanging pendulum) ahead, the
# time scale of a pump of the swing-up; the replay buffer holds a whole 200k-step run, so nothing
# is forgotten; 5000 steps (5 episodes) of uniformly random torque seed it with swings before
# learning. policy_kwargs is a YAML mapping, which rl_zoo3 passes on as it is (it evaluates a
# string of Python), so that rip-gym reads it without evaluating code.
#
# RotaryInvertedPendulum-v0 (the env before the calibration study, on which the shipped sac.zip was
# trained) has the same hyperparameters.
RotaryInvertedPendulum-v1: &defaults
  n_timesteps: 200000
  # Few envs: an off-policy method's cost is its updates.
  n_envs: 4
  policy: MlpPolicy
  learning_rate: 3.0e-4
  buffer_size: 200000
  learning_starts: 5000
  batch_size: 256
  tau: 0.005
  gamma: 0.99
  # With 4 envs: 2 updates per 4 env steps, 100k updates in a 200k-step run.
  train_freq: 1
  gradient_steps: 2
  ent_coef: auto
  # 64x64, not SB3's 256x256: on the default env both swing up 20 of 20 held-out seeds after 200k
  # steps (100 % from 30k on), but 64x64 trains in 12.5 min instead of 28 (on one shared core) and
  # saves 0.26 MB instead of 3 MB. (256x256 balances with less torque, ∫u²dt 0.30 vs 0.52, and a
  # higher return.)
  policy_kwargs:
    net_arch: [64, 64]
RotaryInvertedPendulum-v0: *defaults
