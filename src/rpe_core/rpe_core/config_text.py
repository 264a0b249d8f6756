"""The words of the configuration, apart from its logic (config.py): the source of every
default that the presets do not switch (config.yaml's ``sources``) and one help line per
settable field (rpe-train's flags and their --help)."""

# Sources of the defaults that the presets do not switch (config.yaml's ``sources``).
FIELD_SOURCES = {
    'agent.batch_size': '[paper] mini-batch of 256',
    'agent.actor_lr': '[paper] Adam, actor lr 3e-4',
    'agent.critic_lr': '[paper] Adam, critic lr 3e-4',
    'agent.hidden': '[paper] two hidden layers of 256',
    'agent.gamma': '[paper][TD3] discount 0.99',
    'agent.tau': '[paper][TD3] Polyak rate 0.005',
    'agent.policy_noise': '[paper][TD3] target policy smoothing std 0.2',
    'agent.noise_clip': '[paper][TD3] smoothing noise clipped to +-0.5',
    'agent.policy_delay': '[paper][TD3] actor and targets every 2 critic updates',
    'agent.exploration_noise': '[paper][TD3] N(0, 0.1) exploration',
    'agent.autotune_alpha': '[paper][SAC] automatic entropy tuning',
    'agent.target_entropy': '[paper][SAC] null = -|A|',
    'agent.log_std_min': '[paper][SAC] log-std clamped to [-20, 2]',
    'agent.log_std_max': '[paper][SAC] log-std clamped to [-20, 2]',
    'agent.xi_mode': '[ref] xi2, xi3 calibrated once after the first update to '
                     'mean(TD^2)/mean(error), then fixed (rpe_per_td3.py; the paper gives '
                     'no values)',
    'agent.xi': "[ref] initial scales 1.0 (the paper gives no values)",
    'agent.alpha_init': '[ref] init_temperature 0.01 (rpe_per_sac.py; the paper is silent)',
    'agent.alpha_lr': '[ref] log_alpha Adam lr 1e-3 (rpe_per_sac.py; the paper is silent)',
    'agent.device': '[choice] cpu',
    'env': '[choice] gymnasium -v5 (the paper used gym -v4; both are supported)',
    'steps': '[paper] 1M environment steps',
    'start_steps': '[ref] 1,000 random warm-up steps for every method (the paper is silent; '
                   'TD3\'s code 25,000)',
    'eval_every': '[paper] every 10,000 steps',
    'eval_episodes': '[paper] 10 deterministic episodes',
    'buffer_size': '[paper][TD3] 1M transitions',
    'updates_per_step': '[paper] one gradient update per environment step',
    'normalize_observation': '[paper] raw observations (the paper does not normalise them)',
}


# One help line per settable field: rpe-train's flags (and their --help) come from here;
# the default shown next to it is read from the dataclass.
FIELD_HELP = {
    'algo': 'the agent',
    'buffer': 'the replay strategy',
    'preset': "paper: the paper's stated choices; reference: the authors' code's "
              '(see config.PRESET_CHOICES)',
    'env': 'Gymnasium id with a Box action space: Hopper-v5, pkg.module:Id-v0 (imports '
           'pkg.module), or ros:path/robot.yaml (a robot over ROS topics)',
    'env_kwargs': 'keyword arguments of the env, a YAML/JSON mapping, e.g. '
                  '\'{"reset_noise_scale": 0.01}\'',
    'gym_packages': 'modules to import before making the env (they register its id)',
    'wrappers': 'wrappers applied in order: flatten_observation (Dict observations), '
                'time_limit:N',
    'steps': 'environment steps',
    'seed': 'seed of the run (the evaluation env uses seed + 100)',
    'start_steps': 'random warm-up steps before learning',
    'eval_every': 'environment steps between evaluations',
    'eval_episodes': 'deterministic episodes per evaluation',
    'buffer_size': 'replay capacity, in transitions',
    'updates_per_step': 'gradient updates per environment step',
    'checkpoint_every': 'environment steps between checkpoints (taken at the next episode '
                        'end, and at the end of the run; 0 = none)',
    'normalize_observation': 'train on observations normalised by their running mean and '
                             'std (clipped to +-10, frozen at evaluation; saved in '
                             'checkpoints and exports)',
    'agent.batch_size': 'mini-batch size',
    'agent.actor_lr': 'Adam learning rate of the actor',
    'agent.critic_lr': 'Adam learning rate of the critic',
    'agent.hidden': 'hidden layer widths of the actor and the critic',
    'agent.gamma': 'discount',
    'agent.tau': 'Polyak rate of the target networks',
    'agent.policy_noise': 'TD3: std of the target policy smoothing noise',
    'agent.noise_clip': 'TD3: the smoothing noise is clipped to +-this',
    'agent.policy_delay': 'TD3: critic updates per actor and target update',
    'agent.exploration_noise': 'TD3: std of the Gaussian exploration noise',
    'agent.autotune_alpha': 'SAC: tune the entropy coefficient automatically',
    'agent.target_entropy': 'SAC: target entropy (null = -|A|)',
    'agent.alpha_init': 'SAC: initial entropy coefficient',
    'agent.alpha_lr': 'SAC: Adam learning rate of log alpha',
    'agent.log_std_min': 'SAC: lower clamp of the log-std',
    'agent.log_std_max': 'SAC: upper clamp of the log-std',
    'agent.actor_q': 'TD3: the Q the actor maximises, q1 (TD3) or min (min(Q1, Q2))',
    'agent.xi_mode': 'EMCN loss scales xi2, xi3: fixed, or calibrate after the first update',
    'agent.xi': 'EMCN loss scales xi1 xi2 xi3',
    'agent.device': 'cpu | cuda | cuda:N | auto (cuda when available)',
    'agent.precision': 'fp32 | bf16 (autocast matmuls) | auto (bf16 on CUDA or a CPU with '
                       'avx512_bf16 or AMX, else fp32); see precision.py',
}
