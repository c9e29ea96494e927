# Example sweep: two learning rates × two seeds at train.yaml's budget (4 runs of ~5 min).
#   python -m agents.sweep configs/sweep.yaml                # one after another
#   python -m agents.sweep configs/sweep.yaml --backend ray  # Ray Tune
# The format (grid or random search) is in agents/sweep/search.py.
name: lr_sweep              # runs/lr_sweep/<trial>/ and runs/lr_sweep/trials.{csv,md,png}
config: train.yaml          # every trial starts from this train.py config
parameters:
  ppo.learning_rate: [1.0e-4, 3.0e-4]
seeds: [0, 1]
evaluation_episodes: 4      # the trained policy after training, seeds 10000…10003
