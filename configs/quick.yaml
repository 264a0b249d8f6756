# A smoke run of about a minute on a 2-core CPU: TD3 + RPE-PER on Hopper-v5, 3000 steps
# (1000 random, then 2000 updates on small networks), evaluated every 1000 steps over 3
# episodes. It checks that everything runs, not how well anything learns.
# `rpe-train --config configs/quick.yaml --out runs/quick`
# (the ROS stack: `ros2 run rpe_learner_node train --config configs/quick.yaml --out runs/quick-stack`).
algo: td3
buffer: rpe
env: Hopper-v5
steps: 3000
start_steps: 1000
eval_every: 1000
eval_episodes: 3
buffer_size: 10000
checkpoint_every: 1000
agent:
  batch_size: 64
  hidden: [64, 64]
