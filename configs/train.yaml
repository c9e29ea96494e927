# Default config of `python train.py` (the same values as
# agents.training.DEFAULTS; tested). Override any key on the command
# line: `python train.py --set total_timesteps=200000 ppo.learning_rate=1e-4 env.frame_skip=10`.
name: ppo_shielded          # run folder: runs/<name>/ (-2, -3, ... if it exists)
algorithm: ppo              # ppo, or ppo_lagrangian (PPO-Lagrangian on info["cost"]; options below)
seed: 0
total_timesteps: 600000     # env steps over all envs (1 env step = 20 physics steps of 1 ms)
n_envs: 2                   # parallel env processes (one per core)
shield:                     # InvarianceShield options; `--no-shield` sets enabled: false
  enabled: true
  solver: active_set
  mode: sampled
  margin: 0.001             # m added to the human spheres and the table
intervention_penalty: 0.1   # reward -= 0.1 * shield_active (fraction of corrected physics steps)
checkpoint_every: 20000     # env steps
eval_episodes: 20           # after training: trained vs random policy, seeds 10000-10019
train_episode_seconds: null # s, training episodes only (null: env's episode_seconds); eval keeps env's
compare_unshielded: false   # true (--compare-unshielded): also train unshielded, same budget
vec_normalize: true         # VecNormalize observations and rewards (saved as vecnormalize.pkl)
runs_dir: runs
env:                        # PandaHuman-v0 options (see configs/panda_human.yaml)
  action: ee_velocity       # 3-D end-effector velocity commands (the env computes the torque)
  weight_progress: 3.0      # s/m: reward += 3 * the speed at which |p - goal| falls
  weight_precision: 1.0     # reward += 1 - tanh(|p - goal| / goal_tolerance): the goal's centre pays
ppo:                        # stable_baselines3.PPO keywords
  learning_rate: 0.0003
  n_steps: 512              # per env: 1024 samples per update with 2 envs
  batch_size: 64
  n_epochs: 10
  gamma: 0.98
  gae_lambda: 0.95
  clip_range: 0.2
  ent_coef: 0.0
  policy_kwargs:
    net_arch: [128, 128]
    log_std_init: -1.0      # initial action std 0.37 (of env.ee_speed)
lagrangian:                 # algorithm: ppo_lagrangian only (OmniSafe PPOLag's defaults)
  cost_limit: 25.0          # episode cost allowed (cost = 1 per env step inside a human sphere)
  lambda_init: 0.001        # initial Lagrange multiplier
  lambda_lr: 0.035          # its Adam learning rate (one step per rollout)
