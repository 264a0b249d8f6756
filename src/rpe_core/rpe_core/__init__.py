"""rpe_core: the ROS-free learning core of rpe-ros.

Plain Python + numpy + torch. The ROS nodes, the in-process trainer ``rpe-train``,
the benchmarks and the tests all drive this same code.

Torch's thread count adapts while a run learns (``training/threads.py``): one thread, or
all cores while they are free. OpenMP's idle threads keep their runtime's default of
spinning for a short while (libgomp: 300,000 polls) before they sleep,
which is what makes a second thread pay on a TD3 update; a loaded machine, where spinning
threads wait on each other, is handled by falling back to one thread, not by making every
wait a sleep. ``OMP_WAIT_POLICY`` and ``GOMP_SPINCOUNT`` set by the caller are kept.
"""
__version__ = '0.1.0'

# The Python API (docs/python-api.md). Loaded on first use, so that importing a light module
# (rpe_core.config, rpe_core.transport.wire) loads neither the training code nor torch.
_API = {
    'TrainConfig': ('rpe_core.config', 'TrainConfig'),
    'AgentConfig': ('rpe_core.config', 'AgentConfig'),
    'load_config': ('rpe_core.config', 'load_config'),
    'train': ('rpe_core.training.loop', 'train'),
    'load_policy': ('rpe_core.evaluation.policy', 'load_policy'),
    'ReplayBuffer': ('rpe_core.replay.buffer', 'ReplayBuffer'),
    'make_strategy': ('rpe_core.replay.strategies', 'make_strategy'),
    'TransitionBatch': ('rpe_core.replay.api', 'TransitionBatch'),
}
__all__ = sorted(_API) + ['__version__']


def __getattr__(name):
    if name not in _API:
        raise AttributeError(f'module {__name__!r} has no attribute {name!r}')
    import importlib
    module, attr = _API[name]
    value = getattr(importlib.import_module(module), attr)
    globals()[name] = value
    return value
