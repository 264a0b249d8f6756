"""Learner node: TD3/SAC with the EMCN critic; computes RPE priorities, publishes policy parameters and training statistics; the one-command stack launcher."""
